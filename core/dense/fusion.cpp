// Depth-map fusion per reference keyframe and the additive voxel hash (see fusion.hpp).
#include "core/dense/fusion.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

// Neighbouring depths differing by more than this fraction are treated as a depth discontinuity
// and not used for the normal.
constexpr double kNormalDiscontinuity = 0.05;
constexpr int kNormalReach = 4;
// Lowest weight of a sample in the voxel mean (scores may be close to tau = 0.3, or below 0 for
// other matchers' conventions; every kept sample still counts a little).
constexpr float kMinWeightScore = 0.05f;
// Voxel coordinates are packed into 21 bits each around this offset.
constexpr std::int64_t kKeyOffset = 1 << 20;

}  // namespace

DepthMap fuse_reference_depths(std::span<const std::span<const DepthSample>> pairs, int width, int height,
                               double max_relative_difference) {
  const std::size_t npix = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  DepthMap out;
  out.width = width;
  out.height = height;
  out.depth.assign(npix, 0.0f);
  out.score_sum.assign(npix, 0.0f);
  out.support.assign(npix, 0);
  out.sigma.assign(npix, 0.0f);
  // Compressed rows: the samples of each pixel side by side.
  std::vector<std::uint32_t> offset(npix + 1, 0);
  for (const auto& p : pairs)
    for (const DepthSample& s : p)
      if (s.pixel < npix && s.depth > 0.0f) ++offset[s.pixel + 1];
  for (std::size_t i = 0; i < npix; ++i) offset[i + 1] += offset[i];
  std::vector<DepthSample> slots(offset[npix]);
  std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
  for (const auto& p : pairs)
    for (const DepthSample& s : p)
      if (s.pixel < npix && s.depth > 0.0f) slots[fill[s.pixel]++] = s;

  std::vector<float> depths;
  for (std::size_t px = 0; px < npix; ++px) {
    const std::uint32_t b = offset[px], e = offset[px + 1];
    const std::uint32_t n = e - b;
    if (n == 0) continue;
    if (n == 1) {
      out.depth[px] = slots[b].depth;
      out.score_sum[px] = slots[b].score;
      out.support[px] = 1;
      out.sigma[px] = slots[b].sigma;
      ++out.valid;
      continue;
    }
    depths.assign(n, 0.0f);
    for (std::uint32_t k = 0; k < n; ++k) depths[k] = slots[b + k].depth;
    std::nth_element(depths.begin(), depths.begin() + n / 2, depths.end());
    const double median = depths[n / 2];
    const double tol = max_relative_difference * median;
    double wsum = 0.0, wdepth = 0.0, wvar = 0.0;
    float score_sum = 0.0f;
    std::uint32_t inliers = 0;
    bool sigma_known = true;
    for (std::uint32_t k = b; k < e; ++k) {
      if (std::abs(slots[k].depth - median) > tol) continue;
      const double w = std::max(slots[k].score, kMinWeightScore);
      wsum += w;
      wdepth += w * slots[k].depth;
      wvar += w * w * static_cast<double>(slots[k].sigma) * slots[k].sigma;
      sigma_known = sigma_known && slots[k].sigma > 0.0f;
      score_sum += slots[k].score;
      ++inliers;
    }
    if (inliers < 2 || 2 * inliers < n) continue;
    out.depth[px] = static_cast<float>(wdepth / wsum);
    // The weighted mean's sigma as if the pairs' errors were independent (they share the
    // reference window, so it is optimistic; consistent_points() measures the true scale).
    out.sigma[px] = sigma_known ? static_cast<float>(std::sqrt(wvar) / wsum) : 0.0f;
    out.score_sum[px] = score_sum;
    out.support[px] = static_cast<std::uint16_t>(std::min<std::uint32_t>(inliers, 65535));
    ++out.valid;
  }
  return out;
}

namespace {

// One neighbour's view of a reference pixel's point: its depth there and the point's depth in it.
struct Observation {
  std::uint32_t pixel = 0;      // in the neighbour's map
  std::uint16_t neighbour = 0;
  float depth_seen = 0.0f;      // the neighbour's depth at the projection
  double depth_expected = 0.0;  // the reference point's depth in the neighbour's camera
};

float sigma_at(const DepthMap& m, std::size_t i) { return m.sigma.size() == m.depth.size() ? m.sigma[i] : 0.0f; }

}  // namespace

std::vector<ConsistentPoint> consistent_points(const DepthView& ref, std::span<const DepthView> neighbours,
                                               double max_relative_difference, int min_agreeing, double sigmas,
                                               double* noise_scale) {
  std::vector<ConsistentPoint> out;
  if (noise_scale) *noise_scale = 1.0;
  if (!ref.map || !ref.rays || ref.map->valid == 0) return out;
  const DepthMap& d = *ref.map;
  struct Nb {
    const DepthView* view;
    SE3d T_k_r, T_r_k;
  };
  std::vector<Nb> nbs;
  for (const DepthView& v : neighbours) {
    if (!v.map || !v.camera || v.map->valid == 0 || v.map->width != v.camera->width() ||
        v.map->height != v.camera->height())
      continue;
    const SE3d T_k_r = v.T_w_c.inverse() * ref.T_w_c;
    nbs.push_back({&v, T_k_r, T_k_r.inverse()});
  }
  // Every (pixel, neighbour) observation, grouped by reference pixel in pixel order.
  std::vector<Observation> obs;
  std::vector<std::uint32_t> begin;  // per valid reference pixel, its first observation
  std::vector<std::uint32_t> pixels;
  obs.reserve(d.valid * std::min<std::size_t>(nbs.size(), 4));
  begin.reserve(d.valid + 1);
  pixels.reserve(d.valid);
  for (std::size_t i = 0; i < d.depth.size(); ++i) {
    const float z = d.depth[i];
    if (z <= 0.0f) continue;
    pixels.push_back(static_cast<std::uint32_t>(i));
    begin.push_back(static_cast<std::uint32_t>(obs.size()));
    const int x = static_cast<int>(i % static_cast<std::size_t>(d.width));
    const int y = static_cast<int>(i / static_cast<std::size_t>(d.width));
    const Eigen::Vector2d xn = ref.rays->normalized(x, y);
    const Eigen::Vector3d p(xn.x() * z, xn.y() * z, z);
    for (std::size_t n = 0; n < nbs.size(); ++n) {
      const Nb& nb = nbs[n];
      const Eigen::Vector3d pk = nb.T_k_r * p;
      if (!(pk.z() > 0.0)) continue;
      const auto px = nb.view->camera->project(pk);
      if (!px || !nb.view->camera->in_image(*px)) continue;
      const int kx = static_cast<int>(std::lround(px->x())), ky = static_cast<int>(std::lround(px->y()));
      const std::size_t ki = static_cast<std::size_t>(ky) * static_cast<std::size_t>(nb.view->map->width) +
                             static_cast<std::size_t>(kx);
      const float dk = nb.view->map->depth[ki];
      if (dk <= 0.0f) continue;
      obs.push_back({static_cast<std::uint32_t>(ki), static_cast<std::uint16_t>(n), dk, pk.z()});
    }
  }
  begin.push_back(static_cast<std::uint32_t>(obs.size()));

  // The predicted sigma of a difference: the reference depth's, carried to the neighbour's depth
  // (first order: proportionally), and the neighbour's, in quadrature. 0 when either is unknown.
  auto combined_sigma = [&](std::size_t ref_pixel, const Observation& o) {
    const float sr = sigma_at(d, ref_pixel), sk = sigma_at(*nbs[o.neighbour].view->map, o.pixel);
    if (!(sr > 0.0f) || !(sk > 0.0f)) return 0.0;
    const double srk = static_cast<double>(sr) * o.depth_expected / d.depth[ref_pixel];
    return std::sqrt(srk * srk + static_cast<double>(sk) * sk);
  };
  double scale = 1.0;
  if (sigmas > 0.0) {
    // Differences within the gross gate, in predicted sigmas; their MAD is the noise scale.
    std::vector<float> normalised;
    normalised.reserve(obs.size());
    for (std::size_t j = 0; j < pixels.size(); ++j)
      for (std::uint32_t k = begin[j]; k < begin[j + 1]; ++k) {
        const Observation& o = obs[k];
        const double diff = std::abs(static_cast<double>(o.depth_seen) - o.depth_expected);
        if (diff > kConsistencyGate * o.depth_expected) continue;
        const double sc = combined_sigma(pixels[j], o);
        if (sc > 0.0) normalised.push_back(static_cast<float>(diff / sc));
      }
    if (normalised.size() >= kMinScaleSamples) {
      auto mid = normalised.begin() + static_cast<std::ptrdiff_t>(normalised.size() / 2);
      std::nth_element(normalised.begin(), mid, normalised.end());
      if (*mid > 0.0f) scale = *mid / 0.6745;
    }
  }
  if (noise_scale) *noise_scale = scale;
  out.reserve(d.valid);
  for (std::size_t j = 0; j < pixels.size(); ++j) {
    const std::size_t i = pixels[j];
    const float z = d.depth[i];
    const double s0 = sigma_at(d, i);
    const double w0 = d.support[i];
    double wsum = w0, zsum = static_cast<double>(z) * w0;
    double wvar = w0 * w0 * s0 * s0;
    bool sigma_known = s0 > 0.0;
    float score_sum = d.score_sum[i];
    std::uint32_t samples = d.support[i];
    int agree = 0, contradict = 0;
    const int observed = static_cast<int>(begin[j + 1] - begin[j]);
    const int x = static_cast<int>(i % static_cast<std::size_t>(d.width));
    const int y = static_cast<int>(i / static_cast<std::size_t>(d.width));
    const Eigen::Vector2d xn = ref.rays->normalized(x, y);
    const Eigen::Vector3d p(xn.x() * z, xn.y() * z, z);
    for (std::uint32_t k = begin[j]; k < begin[j + 1]; ++k) {
      const Observation& o = obs[k];
      const Nb& nb = nbs[o.neighbour];
      const double diff = std::abs(static_cast<double>(o.depth_seen) - o.depth_expected);
      const double sc = sigmas > 0.0 ? combined_sigma(i, o) : 0.0;
      const double floor = kConsistencyFloor * o.depth_expected;
      const double bound = sc > 0.0 ? std::clamp(sigmas * scale * sc, floor, kConsistencyGate * o.depth_expected)
                                    : max_relative_difference * o.depth_expected;
      if (diff <= bound) {
        ++agree;
        // The neighbour's estimate: the point moved along its own ray to its depth, seen from ref.
        const Eigen::Vector3d pk = nb.T_k_r * p;
        const double zk = (nb.T_r_k * (pk * (o.depth_seen / pk.z()))).z();
        const DepthMap& m = *nb.view->map;
        const double sk = sigma_at(m, o.pixel);
        const double wk = m.support[o.pixel];
        wsum += wk;
        zsum += wk * zk;
        wvar += wk * wk * sk * sk;
        sigma_known = sigma_known && sk > 0.0;
        score_sum += m.score_sum[o.pixel];
        samples += m.support[o.pixel];
      } else if (o.depth_seen > o.depth_expected) {
        ++contradict;  // the neighbour sees through the point: free-space violation
      }
    }
    // Unconfirmable points are only kept when there is nothing to check against at all (a map of
    // two keyframes, pair mode): at the rim of the explored area they are mostly wrong.
    // One agreeing neighbour among several that see the point is weak evidence: the neighbours'
    // depth maps come partly from the same image pairs as ref's, so a shared wrong match agrees
    // with itself. Where two or more observe it, `min_agreeing` of them must agree.
    const int need = std::max(1, std::min(min_agreeing, observed));
    if (!((agree >= need && agree >= contradict) || (observed == 0 && nbs.empty()))) continue;
    ConsistentPoint c;
    c.pixel = static_cast<std::uint32_t>(i);
    c.depth = static_cast<float>(zsum / wsum);
    c.score_sum = score_sum;
    c.samples = static_cast<std::uint16_t>(std::min<std::uint32_t>(samples, 65535));
    c.views = static_cast<std::uint16_t>(1 + agree);
    c.sigma = sigma_known ? static_cast<float>(scale * std::sqrt(wvar) / wsum) : 0.0f;
    out.push_back(c);
  }
  return out;
}

void drop_uncertain_points(std::vector<ConsistentPoint>& points, double ratio) {
  if (!(ratio > 0.0)) return;
  std::vector<float> rel;
  rel.reserve(points.size());
  for (const ConsistentPoint& c : points)
    if (c.sigma > 0.0f && c.depth > 0.0f) rel.push_back(c.sigma / c.depth);
  if (rel.empty()) return;
  const auto mid = rel.begin() + static_cast<std::ptrdiff_t>(rel.size() / 2);
  std::nth_element(rel.begin(), mid, rel.end());
  const double bound = ratio * static_cast<double>(*mid);
  std::erase_if(points, [bound](const ConsistentPoint& c) {
    return c.sigma > 0.0f && c.depth > 0.0f && static_cast<double>(c.sigma / c.depth) > bound;
  });
}

VoxelSum& VoxelSum::operator+=(const VoxelSum& o) {
  weight += o.weight;
  weighted_point += o.weighted_point;
  weighted_normal += o.weighted_normal;
  weighted_color += o.weighted_color;
  weighted_sigma += o.weighted_sigma;
  interpolated_point += o.interpolated_point;
  interpolated_normal += o.interpolated_normal;
  interpolated_color += o.interpolated_color;
  score_sum += o.score_sum;
  samples += o.samples;
  views += o.views;
  interpolated += o.interpolated;
  if (o.creator != kNoId && (creator == kNoId || o.creator_weight > creator_weight)) {
    creator = o.creator;
    creator_weight = o.creator_weight;
  }
  return *this;
}

VoxelSum& VoxelSum::operator-=(const VoxelSum& o) {
  weight -= o.weight;
  weighted_point -= o.weighted_point;
  weighted_normal -= o.weighted_normal;
  weighted_color -= o.weighted_color;
  weighted_sigma -= o.weighted_sigma;
  interpolated_point -= o.interpolated_point;
  interpolated_normal -= o.interpolated_normal;
  interpolated_color -= o.interpolated_color;
  score_sum -= o.score_sum;
  samples -= std::min(samples, o.samples);
  views -= std::min(views, o.views);
  interpolated -= std::min(interpolated, o.interpolated);
  if (o.creator != kNoId && o.creator == creator) {
    creator = kNoId;
    creator_weight = 0.0;
  }
  return *this;
}

VoxelCloud::VoxelCloud(double voxel_size) : voxel_size_(voxel_size) {
  if (!(voxel_size > 0.0) || !std::isfinite(voxel_size))
    throw InputError("VoxelCloud: voxel size " + std::to_string(voxel_size) + " must be positive and finite");
  clear();
}

void VoxelCloud::clear() {
  keys_.assign(std::size_t{1} << 16, kEmpty);
  sums_.assign(keys_.size(), VoxelSum{});
  used_ = occupied_ = 0;
}

std::uint64_t VoxelCloud::key(const Eigen::Vector3d& p) const {
  auto cell = [&](double v) {
    const auto c = static_cast<std::int64_t>(std::floor(v / voxel_size_)) + kKeyOffset;
    return static_cast<std::uint64_t>(std::clamp<std::int64_t>(c, 0, (std::int64_t{1} << 21) - 1));
  };
  return (cell(p.x()) << 42) | (cell(p.y()) << 21) | cell(p.z());
}

namespace {
std::size_t slot_of(std::uint64_t key, std::size_t mask) {
  std::uint64_t h = key * 0x9e3779b97f4a7c15ULL;
  h ^= h >> 29;
  return static_cast<std::size_t>(h) & mask;
}
}  // namespace

VoxelSum* VoxelCloud::find(std::uint64_t k) {
  const std::size_t mask = keys_.size() - 1;
  for (std::size_t s = slot_of(k, mask);; s = (s + 1) & mask) {
    if (keys_[s] == k) return &sums_[s];
    if (keys_[s] == kEmpty) return nullptr;
  }
}

VoxelSum& VoxelCloud::cell(std::uint64_t k) {
  if (2 * (used_ + 1) > keys_.size()) grow();
  const std::size_t mask = keys_.size() - 1;
  std::size_t s = slot_of(k, mask);
  while (keys_[s] != k && keys_[s] != kEmpty) s = (s + 1) & mask;
  if (keys_[s] == kEmpty) {
    keys_[s] = k;
    ++used_;
  }
  return sums_[s];
}

void VoxelCloud::grow() {
  // Emptied cells are dropped on the way; the table doubles only when it is really full.
  std::vector<std::uint64_t> old_keys = std::move(keys_);
  std::vector<VoxelSum> old_sums = std::move(sums_);
  std::size_t cap = old_keys.size();
  while (4 * occupied_ + 4 > cap) cap *= 2;
  keys_.assign(cap, kEmpty);
  sums_.assign(cap, VoxelSum{});
  used_ = 0;
  const std::size_t mask = cap - 1;
  for (std::size_t i = 0; i < old_keys.size(); ++i) {
    if (old_keys[i] == kEmpty || old_sums[i].samples == 0) continue;
    std::size_t s = slot_of(old_keys[i], mask);
    while (keys_[s] != kEmpty) s = (s + 1) & mask;
    keys_[s] = old_keys[i];
    sums_[s] = old_sums[i];
    ++used_;
  }
}

VoxelCloud::Contribution VoxelCloud::contribution(const KeyframeSurface& s) const {
  Contribution out;
  if (!s.rays || s.points.empty()) return out;
  const int w = s.rays->width(), h = s.rays->height();
  const std::size_t npix = static_cast<std::size_t>(w) * static_cast<std::size_t>(h);
  // The normals come from the keyframe's own points, the nearest up to kNormalReach pixels away in
  // each direction (interpolated points lie 4 pixels apart, hole_fill.hpp).
  std::vector<float> depth(npix, 0.0f);
  for (const ConsistentPoint& c : s.points)
    if (c.pixel < npix) depth[c.pixel] = c.depth;
  auto point = [&](int x, int y, float z) {
    const Eigen::Vector2d xn = s.rays->normalized(x, y);
    return Eigen::Vector3d(xn.x() * z, xn.y() * z, z);
  };
  // The nearest point up to kNormalReach pixels away in direction (dx, dy), if on the same surface.
  auto neighbour = [&](int x, int y, int dx, int dy, float z, Eigen::Vector3d& p) {
    for (int step = 1; step <= kNormalReach; ++step) {
      const int nx = x + step * dx, ny = y + step * dy;
      if (nx < 0 || ny < 0 || nx >= w || ny >= h) return false;
      const float zn = depth[static_cast<std::size_t>(ny) * static_cast<std::size_t>(w) + static_cast<std::size_t>(nx)];
      if (zn <= 0.0f) continue;
      if (std::abs(zn - z) > kNormalDiscontinuity * z) return false;
      p = point(nx, ny, zn);
      return true;
    }
    return false;
  };
  const Eigen::Matrix3d R = s.T_w_c.linear();
  // Aggregate per cell first, so that a keyframe counts once in a cell's `views`.
  std::vector<std::pair<std::uint64_t, VoxelSum>> local;
  local.reserve(s.points.size());
  for (const ConsistentPoint& c : s.points) {
    if (c.pixel >= npix) continue;
    const int x = static_cast<int>(c.pixel % static_cast<std::uint32_t>(w));
    const int y = static_cast<int>(c.pixel / static_cast<std::uint32_t>(w));
    const Eigen::Vector3d pc = point(x, y, c.depth);
    Eigen::Vector3d l, r, u, dn;
    const bool hl = neighbour(x, y, -1, 0, c.depth, l), hr = neighbour(x, y, 1, 0, c.depth, r);
    const bool hu = neighbour(x, y, 0, -1, c.depth, u), hd = neighbour(x, y, 0, 1, c.depth, dn);
    Eigen::Vector3d normal_c = -pc.normalized();
    if ((hl || hr) && (hu || hd)) {
      const Eigen::Vector3d gx = (hr ? r : pc) - (hl ? l : pc), gy = (hd ? dn : pc) - (hu ? u : pc);
      const Eigen::Vector3d n = gx.cross(gy);
      if (n.norm() > 0.0) normal_c = n.normalized();
      if (normal_c.dot(pc) > 0.0) normal_c = -normal_c;  // towards the camera
    }
    Eigen::Vector3f rgb(128.0f, 128.0f, 128.0f);
    if (!s.color.empty() && s.color.type() == CV_8UC3) {
      const cv::Vec3b col = s.color.at<cv::Vec3b>(y, x);
      rgb = Eigen::Vector3f(col[2], col[1], col[0]);
    } else if (!s.gray.empty() && s.gray.type() == CV_8UC1) {
      const float g = s.gray.at<std::uint8_t>(y, x);
      rgb = Eigen::Vector3f(g, g, g);
    }
    const Eigen::Vector3d pw = s.T_w_c * pc;
    VoxelSum v;
    if (c.interpolated()) {
      v.interpolated_point = pw;
      v.interpolated_normal = (R * normal_c).cast<float>();
      v.interpolated_color = rgb;
      v.interpolated = c.samples;
    } else {
      const double wgt = static_cast<double>(c.samples) *
                         std::max(c.score_sum / std::max<float>(1.0f, c.samples), kMinWeightScore);
      v.weight = wgt;
      v.weighted_point = wgt * pw;
      v.weighted_normal = static_cast<float>(wgt) * (R * normal_c).cast<float>();
      v.weighted_color = static_cast<float>(wgt) * rgb;
      v.weighted_sigma = wgt * c.sigma;
    }
    v.score_sum = c.score_sum;
    v.samples = c.samples;
    local.emplace_back(key(pw), v);
  }
  std::sort(local.begin(), local.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  for (std::size_t i = 0; i < local.size();) {
    std::size_t j = i + 1;
    VoxelSum sum = local[i].second;
    for (; j < local.size() && local[j].first == local[i].first; ++j) sum += local[j].second;
    sum.views = sum.interpolated < sum.samples ? 1 : 0;  // this keyframe, once per cell, if it measured there
    sum.creator = s.id;
    // Interpolated samples (weight 0) count for less than any measured ones.
    sum.creator_weight = sum.measured() ? sum.weight : 1e-9 * static_cast<double>(sum.interpolated);
    out.emplace_back(local[i].first, sum);
    i = j;
  }
  return out;
}

void VoxelCloud::add(const Contribution& contribution) {
  for (const auto& [k, sum] : contribution) {
    VoxelSum& cellsum = cell(k);
    if (cellsum.samples == 0) {
      cellsum = VoxelSum{};
      ++occupied_;
    }
    cellsum += sum;
  }
}

void VoxelCloud::remove(const Contribution& contribution) {
  for (const auto& [k, v] : contribution) {
    VoxelSum* c = find(k);
    if (!c || c->samples == 0) continue;
    *c -= v;
    if (c->samples == 0) {
      *c = VoxelSum{};
      --occupied_;
    }
  }
}

PointCloud VoxelCloud::cloud() const {
  std::vector<std::size_t> slots;
  slots.reserve(occupied_);
  for (std::size_t i = 0; i < keys_.size(); ++i)
    if (keys_[i] != kEmpty && sums_[i].samples > 0 && (!sums_[i].measured() || sums_[i].weight > 0.0))
      slots.push_back(i);
  // Key order: the same cells give the same cloud in the same order on every run.
  std::sort(slots.begin(), slots.end(), [&](std::size_t a, std::size_t b) { return keys_[a] < keys_[b]; });
  PointCloud c;
  c.points.reserve(slots.size());
  c.normals.reserve(slots.size());
  c.colors.reserve(slots.size());
  ScalarField confidence{"confidence", {}}, support{"support", {}}, views{"views", {}},
      interpolated{"interpolated", {}}, sigma{"sigma", {}}, keyframe{kKeyframeScalar, {}};
  confidence.values.reserve(slots.size());
  support.values.reserve(slots.size());
  views.values.reserve(slots.size());
  interpolated.values.reserve(slots.size());
  sigma.values.reserve(slots.size());
  keyframe.values.reserve(slots.size());
  for (std::size_t i : slots) {
    const VoxelSum& v = sums_[i];
    // A cell a measurement reached is placed by its measurements alone; interpolated samples only
    // place the cells no measurement reached (their plain mean: they are all alike).
    const bool measured = v.measured();
    const double weight = measured ? v.weight : std::max<double>(1.0, v.interpolated);
    const Eigen::Vector3d& point_sum = measured ? v.weighted_point : v.interpolated_point;
    const Eigen::Vector3f& normal_sum = measured ? v.weighted_normal : v.interpolated_normal;
    const Eigen::Vector3f& color_sum = measured ? v.weighted_color : v.interpolated_color;
    c.points.push_back((point_sum / weight).cast<float>());
    const float nn = normal_sum.norm();
    c.normals.push_back(nn > 0.0f ? Eigen::Vector3f(normal_sum / nn) : Eigen::Vector3f(0.0f, 0.0f, 1.0f));
    const Eigen::Vector3f rgb = (color_sum / static_cast<float>(weight)).cwiseMax(0.0f).cwiseMin(255.0f);
    c.colors.push_back({static_cast<std::uint8_t>(std::lround(rgb.x())), static_cast<std::uint8_t>(std::lround(rgb.y())),
                        static_cast<std::uint8_t>(std::lround(rgb.z()))});
    confidence.values.push_back(v.score_sum);
    support.values.push_back(static_cast<float>(v.samples - std::min(v.samples, v.interpolated)));
    views.values.push_back(static_cast<float>(v.views));
    interpolated.values.push_back(measured ? 0.0f : 1.0f);
    sigma.values.push_back(measured ? static_cast<float>(std::max(0.0, v.weighted_sigma / v.weight)) : 0.0f);
    keyframe.values.push_back(v.creator == kNoId ? -1.0f : static_cast<float>(v.creator));
  }
  c.scalars = {std::move(confidence),   std::move(support), std::move(views),
               std::move(interpolated), std::move(sigma),   std::move(keyframe)};
  return c;
}

}  // namespace qdslam
