// ORB extraction with our own keypoint distribution (see orb_extractor.hpp).
#include "core/features/orb_extractor.hpp"

#include <tbb/task_group.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/features/area_downscale.hpp"
#include "core/features/fast.hpp"

namespace qdslam {
namespace {

// rBRIEF samples a 31x31 patch; OpenCV rejects keypoints closer than this to the level border.
constexpr int kPatchSize = 31;
constexpr int kHalfPatch = kPatchSize / 2;
constexpr int kEdge = 19;  // >= half patch plus the rotation margin (15 * sqrt(2) ~ 21 is covered by OpenCV's reflect border)

// The equalisation's tile grid (OpenCV's default): fewer, larger tiles follow the smooth mucosa's
// brightness less; smaller ones change their mapping within one descriptor patch as the view moves.
constexpr int kClaheTiles = 8;

std::array<int, kHalfPatch + 1> disc_half_widths();

// The disc's weights for the vector path: per row dy (index dy + kHalfPatch) and lane dx + kHalfPatch
// of a 32-pixel load, dx and dy inside the disc and 0 outside it (and in lane 31, dx = 16).
struct DiscWeights {
  alignas(16) std::array<std::array<std::int16_t, 32>, kPatchSize> dx, dy;
};

const DiscWeights& disc_weights() {
  static const DiscWeights w = [] {
    DiscWeights d{};
    const auto half = disc_half_widths();
    for (int r = 0; r < kPatchSize; ++r) {
      const int dy = r - kHalfPatch;
      for (int lane = 0; lane < 32; ++lane) {
        const int dx = lane - kHalfPatch;
        const bool inside = std::abs(dx) <= half[static_cast<size_t>(std::abs(dy))];
        d.dx[static_cast<size_t>(r)][static_cast<size_t>(lane)] = static_cast<std::int16_t>(inside ? dx : 0);
        d.dy[static_cast<size_t>(r)][static_cast<size_t>(lane)] = static_cast<std::int16_t>(inside ? dy : 0);
      }
    }
    return d;
  }();
  return w;
}

// Orientation by the intensity centroid of a circular patch (Rublee et al. 2011). `half_widths[dy]`
// is the half width of the disc's row dy; rows outside the image are skipped. The moments are
// integer sums, so the vector path (a patch with 32 readable pixels per row) gives the scalar
// one's angle exactly.
float centroid_angle_deg(const cv::Mat& img, cv::Point2f pt, const std::array<int, kHalfPatch + 1>& half_widths) {
  const int cx = cvRound(pt.x), cy = cvRound(pt.y);
  int m01 = 0, m10 = 0;
#if CV_SIMD128
  const bool inside =
      cx - kHalfPatch >= 0 && cx + kHalfPatch + 1 < img.cols && cy - kHalfPatch >= 0 && cy + kHalfPatch < img.rows;
#else
  const bool inside = false;
#endif
  if (inside) {
#if CV_SIMD128
    const DiscWeights& w = disc_weights();
    cv::v_int32x4 mx = cv::v_setzero_s32(), my = cv::v_setzero_s32();
    for (int r = 0; r < kPatchSize; ++r) {
      const std::uint8_t* row = img.ptr<std::uint8_t>(cy + r - kHalfPatch) + cx - kHalfPatch;
      const std::int16_t* wx = w.dx[static_cast<size_t>(r)].data();
      const std::int16_t* wy = w.dy[static_cast<size_t>(r)].data();
      cv::v_uint16x8 p[4];
      cv::v_expand(cv::v_load(row), p[0], p[1]);
      cv::v_expand(cv::v_load(row + 16), p[2], p[3]);
      for (int q = 0; q < 4; ++q) {
        const cv::v_int16x8 v = cv::v_reinterpret_as_s16(p[q]);
        mx += cv::v_dotprod(v, cv::v_load_aligned(wx + 8 * q));
        my += cv::v_dotprod(v, cv::v_load_aligned(wy + 8 * q));
      }
    }
    m10 = cv::v_reduce_sum(mx);
    m01 = cv::v_reduce_sum(my);
#endif
  } else {
    // Keypoints lie kEdge > kHalfPatch + 1 pixels inside the level, so this only guards a caller
    // that breaks that, with clamped loop bounds.
    for (int dy = -kHalfPatch; dy <= kHalfPatch; ++dy) {
      const int y = cy + dy;
      if (y < 0 || y >= img.rows) continue;
      const int half_w = half_widths[static_cast<size_t>(std::abs(dy))];
      const int xa = std::max(-half_w, -cx), xb = std::min(half_w, img.cols - 1 - cx);
      const std::uint8_t* row = img.ptr<std::uint8_t>(y) + cx;
      int sum = 0, wsum = 0;
      for (int dx = xa; dx <= xb; ++dx) {
        sum += row[dx];
        wsum += dx * row[dx];
      }
      m10 += wsum;
      m01 += dy * sum;
    }
  }
  float a = static_cast<float>(std::atan2(static_cast<double>(m01), static_cast<double>(m10)) * 180.0 / std::numbers::pi);
  if (a < 0) a += 360.0f;
  return a;
}

std::array<int, kHalfPatch + 1> disc_half_widths() {
  std::array<int, kHalfPatch + 1> w{};
  for (int dy = 0; dy <= kHalfPatch; ++dy)
    w[static_cast<size_t>(dy)] = static_cast<int>(std::sqrt(static_cast<double>(kHalfPatch * kHalfPatch - dy * dy)));
  return w;
}

// A quadtree node: its region and the run [begin, end) of the index array holding its keypoints
// (in input order: ties of the response are broken by that order).
struct QuadNode {
  cv::Point2f lo, hi;
  int begin = 0, end = 0;
  int size() const { return end - begin; }
  bool splittable() const { return size() > 1 && (hi.x - lo.x) > 1.0f && (hi.y - lo.y) > 1.0f; }
};

}  // namespace

std::vector<cv::KeyPoint> spread_keypoints(std::vector<cv::KeyPoint> keypoints, int width, int height, int target) {
  if (target <= 0 || keypoints.empty()) return {};
  if (static_cast<int>(keypoints.size()) <= target) return keypoints;

  // The nodes hold runs of one index array, split in place (stably, so each child keeps its
  // parent's order): no keypoint is copied and no per-node container allocated while the tree
  // grows. `nodes` lists the live nodes in creation order; a split node is replaced by its
  // children at the end.
  std::vector<int> index(keypoints.size()), scratch(keypoints.size()), held(keypoints.size());
  std::vector<QuadNode> nodes, next;
  // Root nodes: square-ish cells over the region so the tree splits evenly in x and y.
  const int roots = std::max(1, static_cast<int>(std::lround(static_cast<double>(width) / height)));
  const float root_w = static_cast<float>(width) / roots;
  {
    std::vector<int> count(static_cast<std::size_t>(roots) + 1, 0);
    for (std::size_t i = 0; i < keypoints.size(); ++i) {
      scratch[i] = std::clamp(static_cast<int>(keypoints[i].pt.x / root_w), 0, roots - 1);
      ++count[static_cast<std::size_t>(scratch[i]) + 1];
    }
    for (int r = 0; r < roots; ++r) count[static_cast<std::size_t>(r) + 1] += count[static_cast<std::size_t>(r)];
    for (int r = 0; r < roots; ++r) {
      const int b = count[static_cast<std::size_t>(r)], e = count[static_cast<std::size_t>(r) + 1];
      if (e > b)
        nodes.push_back({{r * root_w, 0.0f}, {(r + 1) * root_w, static_cast<float>(height)}, b, e});
    }
    for (std::size_t i = 0; i < keypoints.size(); ++i)
      index[static_cast<std::size_t>(count[static_cast<std::size_t>(scratch[i])]++)] = static_cast<int>(i);
  }

  // Split the most populated nodes first until there are enough leaves.
  std::vector<char> split;
  std::vector<std::size_t> order;
  while (static_cast<int>(nodes.size()) < target) {
    order.clear();
    for (std::size_t n = 0; n < nodes.size(); ++n)
      if (nodes[n].splittable()) order.push_back(n);
    if (order.empty()) break;
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return nodes[a].size() > nodes[b].size(); });
    split.assign(nodes.size(), 0);
    std::vector<QuadNode> children;
    std::size_t live = nodes.size();
    for (const std::size_t n : order) {
      const QuadNode parent = nodes[n];
      const cv::Point2f mid = (parent.lo + parent.hi) * 0.5f;
      const cv::Point2f lo[4] = {parent.lo, {mid.x, parent.lo.y}, {parent.lo.x, mid.y}, mid};
      const cv::Point2f hi[4] = {mid, {parent.hi.x, mid.y}, {mid.x, parent.hi.y}, parent.hi};
      int count[4] = {0, 0, 0, 0};
      for (int i = parent.begin; i < parent.end; ++i) {
        const cv::Point2f& pt = keypoints[static_cast<std::size_t>(index[static_cast<std::size_t>(i)])].pt;
        const int q = (pt.x >= mid.x ? 1 : 0) + (pt.y >= mid.y ? 2 : 0);
        scratch[static_cast<std::size_t>(i)] = q;
        ++count[q];
      }
      int start[4], fill[4];
      start[0] = parent.begin;
      for (int q = 1; q < 4; ++q) start[q] = start[q - 1] + count[q - 1];
      std::copy(start, start + 4, fill);
      // Stable: through a copy of the run, each quadrant's keypoints in their old order.
      std::copy(index.begin() + parent.begin, index.begin() + parent.end, held.begin() + parent.begin);
      for (int i = parent.begin; i < parent.end; ++i)
        index[static_cast<std::size_t>(fill[scratch[static_cast<std::size_t>(i)]]++)] = held[static_cast<std::size_t>(i)];
      for (int q = 0; q < 4; ++q)
        if (count[q] > 0) children.push_back({lo[q], hi[q], start[q], start[q] + count[q]});
      split[n] = 1;
      live = live - 1 + static_cast<std::size_t>((count[0] > 0) + (count[1] > 0) + (count[2] > 0) + (count[3] > 0));
      if (static_cast<int>(live) >= target) break;
    }
    next.clear();
    for (std::size_t n = 0; n < nodes.size(); ++n)
      if (!split[n]) next.push_back(nodes[n]);
    next.insert(next.end(), children.begin(), children.end());
    nodes.swap(next);
  }

  // The strongest keypoint of each leaf (the first of equals).
  std::vector<cv::KeyPoint> out;
  out.reserve(nodes.size());
  for (const auto& n : nodes) {
    int best = index[static_cast<std::size_t>(n.begin)];
    for (int i = n.begin + 1; i < n.end; ++i) {
      const int k = index[static_cast<std::size_t>(i)];
      if (keypoints[static_cast<std::size_t>(best)].response < keypoints[static_cast<std::size_t>(k)].response) best = k;
    }
    out.push_back(keypoints[static_cast<std::size_t>(best)]);
  }
  if (static_cast<int>(out.size()) > target) {
    std::nth_element(out.begin(), out.begin() + target, out.end(),
                     [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response > b.response; });
    out.resize(static_cast<size_t>(target));
  }
  return out;
}

OrbExtractor::OrbExtractor(const FeatureConfig& config) : config_(config) {
  validate_config(config_);
  const int n = config_.pyramid_levels;
  scales_.resize(static_cast<size_t>(n));
  for (int l = 0; l < n; ++l) scales_[static_cast<size_t>(l)] = std::pow(config_.scale_factor, l);
  // Features per level follow a geometric series of ratio 1/s (the level's linear size rather than its
  // area), which keeps more features on coarse levels and so more robustness to scale change.
  const double ratio = 1.0 / config_.scale_factor;
  const double first = config_.num_features * (1.0 - ratio) / (1.0 - std::pow(ratio, n));
  int assigned = 0;
  targets_.resize(static_cast<size_t>(n));
  for (int l = 0; l < n - 1; ++l) {
    targets_[static_cast<size_t>(l)] = static_cast<int>(std::lround(first * std::pow(ratio, l)));
    assigned += targets_[static_cast<size_t>(l)];
  }
  targets_[static_cast<size_t>(n - 1)] = std::max(0, config_.num_features - assigned);
  half_widths_ = disc_half_widths();
  // Descriptors are computed level by level on the pyramid built for detection (OpenCV's ORB
  // would otherwise build the same pyramid a second time), so OpenCV sees a one-level image.
  // One per level: the levels are described in parallel, and OpenCV does not promise that one
  // cv::ORB may compute on two threads at once.
  for (int l = 0; l < n; ++l)
    descriptors_.push_back(cv::ORB::create(config_.num_features, 1.2f, 1, kEdge, 0, 2, cv::ORB::HARRIS_SCORE,
                                           kPatchSize, config_.fast_threshold));
}

double OrbExtractor::detection_scale(int image_width) const {
  const int w = config_.max_detection_width;
  return w > 0 && image_width > w ? static_cast<double>(image_width) / w : 1.0;
}

std::vector<cv::KeyPoint> OrbExtractor::detect_level(const cv::Mat& img, const cv::Mat& full_mask, int level,
                                                     double scale, OrbStepTimes* times) const {
  CpuLap clock;
  auto lap = [&clock, times](double OrbStepTimes::*step) {
    if (times) clock(times->*step);
  };
  const auto s = static_cast<float>(scale);
  const int cell = config_.grid_cell_px;
  const int x0 = kEdge, y0 = kEdge, x1 = img.cols - kEdge, y1 = img.rows - kEdge;
  std::vector<cv::KeyPoint> all;
  if (x1 - x0 < 8 || y1 - y0 < 8) return all;
  // One FAST pass at the low threshold; its response is the highest threshold at which a corner
  // still passes, so each grid cell can then keep its corners above the normal threshold, or, in a
  // low-contrast cell without any, the weaker ones (the adaptive threshold) — without a FAST call per cell.
  std::vector<cv::KeyPoint> found;
  const cv::Rect roi(x0 - 3, y0 - 3, x1 - x0 + 6, y1 - y0 + 6);
  detect_fast(img(roi), config_.fast_min_threshold, found);
  lap(&OrbStepTimes::fast_ms);
  const int nx = std::max(1, (x1 - x0) / cell), ny = std::max(1, (y1 - y0) / cell);
  const float cw = static_cast<float>(x1 - x0) / nx, ch = static_cast<float>(y1 - y0) / ny;
  // Each corner's grid cell (-1: dropped), then the kept ones grouped by cell in FAST's order
  // within each (a counting sort: the quadtree breaks ties by this order).
  std::vector<int> cell_of(found.size(), -1);
  std::vector<int> start(static_cast<size_t>(nx * ny) + 1, 0);
  std::vector<char> strong(static_cast<size_t>(nx * ny), 0);
  const auto strong_response = static_cast<float>(config_.fast_threshold);
  for (size_t i = 0; i < found.size(); ++i) {
    cv::KeyPoint& kp = found[i];
    kp.pt.x += static_cast<float>(roi.x - x0);
    kp.pt.y += static_cast<float>(roi.y - y0);
    if (kp.pt.x < 0 || kp.pt.y < 0 || kp.pt.x >= x1 - x0 || kp.pt.y >= y1 - y0) continue;
    // The level-0 mask decides: a coarse level's nearest-neighbour mask is too blunt at the edges.
    if (!full_mask.empty()) {
      const int u = std::min(full_mask.cols - 1, cvRound((kp.pt.x + x0) * s));
      const int v = std::min(full_mask.rows - 1, cvRound((kp.pt.y + y0) * s));
      if (full_mask.at<std::uint8_t>(v, u) == 0) continue;
    }
    const int gx = std::min(nx - 1, static_cast<int>(kp.pt.x / cw)), gy = std::min(ny - 1, static_cast<int>(kp.pt.y / ch));
    const int c = gy * nx + gx;
    if (kp.response >= strong_response) strong[static_cast<size_t>(c)] = 1;
    cell_of[i] = c;
  }
  // In a cell with a corner above the normal threshold only those stay; elsewhere all of them.
  for (size_t i = 0; i < found.size(); ++i) {
    const int c = cell_of[i];
    if (c < 0) continue;
    if (strong[static_cast<size_t>(c)] && found[i].response < strong_response) {
      cell_of[i] = -1;
      continue;
    }
    ++start[static_cast<size_t>(c) + 1];
  }
  for (size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];
  all.resize(static_cast<size_t>(start.back()));
  for (size_t i = 0; i < found.size(); ++i)
    if (cell_of[i] >= 0) all[static_cast<size_t>(start[static_cast<size_t>(cell_of[i])]++)] = found[i];
  auto kept = spread_keypoints(std::move(all), x1 - x0, y1 - y0, targets_[static_cast<size_t>(level)]);
  lap(&OrbStepTimes::spread_ms);
  for (auto& kp : kept) {
    kp.pt += cv::Point2f(static_cast<float>(x0), static_cast<float>(y0));
    kp.angle = centroid_angle_deg(img, kp.pt, half_widths_);
    kp.octave = level;
    kp.size = kPatchSize * s;
    kp.pt *= s;  // to image coordinates
  }
  lap(&OrbStepTimes::orientation_ms);
  return kept;
}

bool OrbExtractor::low_contrast(const cv::Mat& img, const cv::Mat& mask) const {
  if (config_.clahe_max_contrast <= 0) return false;
  cv::Scalar mean, stddev;
  if (mask.empty()) {
    cv::meanStdDev(img, mean, stddev);
  } else {
    cv::meanStdDev(img, mean, stddev, mask);
  }
  return stddev[0] < config_.clahe_max_contrast * mean[0];
}

FrameFeatures OrbExtractor::extract(const cv::Mat& gray, const cv::Mat& valid_mask, OrbStepTimes* times) const {
  if (gray.empty()) throw InputError("ORB extraction: empty image");
  if (gray.type() != CV_8UC1)
    throw InputError("ORB extraction: expected an 8-bit single-channel image, got type " + std::to_string(gray.type()));
  if (!valid_mask.empty() && (valid_mask.size() != gray.size() || valid_mask.type() != CV_8UC1))
    throw InputError("ORB extraction: mask must be 8-bit and " + std::to_string(gray.cols) + "x" +
                     std::to_string(gray.rows));
  FrameFeatures out;
  const double base = detection_scale(gray.cols);
  out.level_scales = scales_;
  for (double& s : out.level_scales) s *= base;
  CpuLap clock;
  auto lap = [&clock, times](double OrbStepTimes::*step) {
    if (times) clock(times->*step);
  };
  // A level's corners and descriptors depend on its image alone, so each level is a task of its
  // own, started as soon as its image exists while the caller goes on building the pyramid: a
  // worker thread takes the oldest (largest) levels, the caller the newest once the pyramid is
  // built. The result is assembled in level order, the same whichever thread ran what.
  struct Level {
    cv::Mat img;
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
    OrbStepTimes times;
  };
  std::vector<Level> levels(static_cast<size_t>(config_.pyramid_levels));
  OtherThreadsCpu helpers;
  auto run_level = [&](int l) {
    Level& lv = levels[static_cast<size_t>(l)];
    helpers.run([&] {
      lv.keypoints = describe_level(lv.img, valid_mask, l, out.level_scales[static_cast<size_t>(l)], lv.descriptors,
                                    times ? &lv.times : nullptr);
    });
  };
  tbb::task_group tasks;
  int built = 0;
  cv::Mat level_img = gray;
  for (int l = 0; l < config_.pyramid_levels; ++l) {
    const double s = out.level_scales[static_cast<size_t>(l)];
    if (l > 0 || base > 1.0) {
      const cv::Size sz(cvRound(gray.cols / s), cvRound(gray.rows / s));
      if (sz.width < 2 * kEdge + 8 || sz.height < 2 * kEdge + 8) break;
      // Each level from the previous one. Bilinear in OpenCV's fixed point (SIMD): ~1.7x faster than
      // INTER_LINEAR_EXACT, and the descriptors are computed on these same levels. The finest level
      // of a downscaled pyramid averages (INTER_AREA; at 3/4, as 1280 -> 960, the same result by
      // area_downscale_3_4 at a fraction of the cost): bilinear would alias the noise it drops.
      cv::Mat next_img;
      const bool three_quarters = l == 0 && sz.width * 4 == level_img.cols * 3 && sz.height * 4 == level_img.rows * 3;
      if (!three_quarters || !area_downscale_3_4(level_img, next_img))
        cv::resize(level_img, next_img, sz, 0, 0, l == 0 ? cv::INTER_AREA : cv::INTER_LINEAR);
      level_img = next_img;
      lap(&OrbStepTimes::pyramid_ms);
    }
    // An averaged image is equalised; one at full resolution only when its contrast has collapsed
    // (smoke, haze): otherwise the equalisation would amplify the pixel noise (and on small frames
    // its tiles shrink to a descriptor patch).
    if (l == 0 && config_.clahe_clip > 0 && (base > 1.0 || low_contrast(level_img, valid_mask))) {
      cv::Mat equalised;
      cv::createCLAHE(config_.clahe_clip, cv::Size(kClaheTiles, kClaheTiles))->apply(level_img, equalised);
      level_img = equalised;
    }
    lap(&OrbStepTimes::equalise_ms);
    levels[static_cast<size_t>(l)].img = level_img;
    built = l + 1;
    if (config_.parallel_levels) {
      tasks.run([&run_level, l] { run_level(l); });
    } else {
      run_level(l);
      if (times) clock.restart();  // run_level() timed its own steps
    }
  }
  tasks.wait();
  if (times) {
    clock.restart();
    times->other_threads_ms += helpers.ms();
  }
  std::vector<cv::Mat> descriptors;
  for (int l = 0; l < built; ++l) {
    Level& lv = levels[static_cast<size_t>(l)];
    if (times)
      for (double OrbStepTimes::*step : {&OrbStepTimes::fast_ms, &OrbStepTimes::spread_ms,
                                         &OrbStepTimes::orientation_ms, &OrbStepTimes::descriptor_ms})
        times->*step += lv.times.*step;
    if (lv.keypoints.empty()) continue;
    out.keypoints.insert(out.keypoints.end(), lv.keypoints.begin(), lv.keypoints.end());
    descriptors.push_back(lv.descriptors);
  }
  if (out.keypoints.empty()) {
    out.descriptors = cv::Mat(0, 32, CV_8U);
    return out;
  }
  cv::vconcat(descriptors, out.descriptors);
  return out;
}

std::vector<cv::KeyPoint> OrbExtractor::describe_level(const cv::Mat& img, const cv::Mat& full_mask, int level,
                                                       double scale, cv::Mat& desc, OrbStepTimes* times) const {
  std::vector<cv::KeyPoint> kps = detect_level(img, full_mask, level, scale, times);
  if (kps.empty()) return kps;
  CpuLap clock;
  // rBRIEF on this level (OpenCV blurs it and samples the rotated pattern): level coordinates in,
  // image coordinates kept. compute() may drop keypoints it finds too close to the border and
  // keeps the order of the others, so the survivors are found again by their level position.
  std::vector<cv::KeyPoint> at_level = kps;
  const auto inv = static_cast<float>(1.0 / scale);
  for (auto& kp : at_level) {
    kp.pt *= inv;
    kp.octave = 0;
  }
  descriptors_[static_cast<size_t>(level)]->compute(img, at_level, desc);
  if (at_level.size() != kps.size()) {
    std::vector<cv::KeyPoint> kept;
    size_t j = 0;
    for (const auto& kp : kps) {
      if (j < at_level.size() && cv::norm(kp.pt * inv - at_level[j].pt) < 1e-3f) {
        kept.push_back(kp);
        ++j;
      }
    }
    kps.swap(kept);
  }
  if (times) clock(times->descriptor_ms);
  if (static_cast<int>(kps.size()) != desc.rows) {  // cannot pair them up: leave the level out
    desc.release();
    kps.clear();
  }
  return kps;
}

}  // namespace qdslam
