// densify_pair(): input checks, feature-based densification, seeds from map points, propagation,
// and the pair's cloud in first-camera coordinates; keyframe_pair_input(): that input for a pair
// of a map snapshot's keyframes.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <opencv2/imgproc.hpp>

#include "core/base/stage_clock.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/feature_densify.hpp"
#include "core/dense/image_pyramid.hpp"
#include "core/dense/propagation.hpp"
#include "core/dense/subpixel_refine.hpp"

namespace qdslam {
namespace {

// Converts an 8-bit image to one channel; empty when that is not possible.
cv::Mat as_gray(const cv::Mat& image) {
  if (image.empty() || image.depth() != CV_8U) return {};
  if (image.channels() == 1) return image;
  cv::Mat g;
  if (image.channels() == 3) cv::cvtColor(image, g, cv::COLOR_BGR2GRAY);
  if (image.channels() == 4) cv::cvtColor(image, g, cv::COLOR_BGRA2GRAY);
  return g;
}

bool mask_ok(const cv::Mat& mask, const cv::Mat& image) {
  return mask.empty() || (mask.type() == CV_8UC1 && mask.size() == image.size());
}

std::string check_input(const PairInput& in, const cv::Mat& g1, const cv::Mat& g2) {
  if (g1.empty() || g2.empty()) return "an image of the pair is empty or not 8-bit";
  if (g1.cols != in.cam_first.width() || g1.rows != in.cam_first.height())
    return "the first image is " + std::to_string(g1.cols) + "x" + std::to_string(g1.rows) + ", its camera " +
           std::to_string(in.cam_first.width()) + "x" + std::to_string(in.cam_first.height());
  if (g2.cols != in.cam_second.width() || g2.rows != in.cam_second.height())
    return "the second image is " + std::to_string(g2.cols) + "x" + std::to_string(g2.rows) + ", its camera " +
           std::to_string(in.cam_second.width()) + "x" + std::to_string(in.cam_second.height());
  if (!mask_ok(in.valid_first, g1) || !mask_ok(in.valid_second, g2))
    return "a valid mask is not an 8-bit single-channel image of its image's size";
  if (!in.T_second_first.matrix().allFinite()) return "the relative pose is not finite (NaN or inf)";
  const Eigen::Matrix3d R = in.T_second_first.linear();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() <= 0.0)
    return "the relative pose's rotation is not a rotation";
  return {};
}

std::optional<double> median_depth_of(const PairInput& in) {
  if (in.median_depth > 0.0 && std::isfinite(in.median_depth)) return in.median_depth;
  std::vector<double> z;
  for (const auto& p : in.known_points_first)
    if (p.allFinite() && p.z() > 0.0) z.push_back(p.z());
  if (z.empty()) return std::nullopt;
  auto mid = z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2);
  std::nth_element(z.begin(), mid, z.end());
  return *mid;
}

std::shared_ptr<const RayTable> rays_for(const std::shared_ptr<const RayTable>& given, const PinholeCamera& cam) {
  if (given && given->matches(cam.intrinsics())) return given;
  return std::make_shared<const RayTable>(cam);
}

void fill_result(PairResult& r, const std::vector<PixelMatch>& matches, const PairGeometry& geo, const cv::Mat& color,
                 const cv::Mat& gray, bool build_cloud) {
  const int w = geo.first().width();
  r.samples.reserve(matches.size());
  r.second_px.reserve(matches.size());
  for (const PixelMatch& m : matches) {
    r.samples.push_back({static_cast<std::uint32_t>(m.first.y * w + m.first.x), m.depth, m.score, m.sigma});
    r.second_px.push_back(m.second_px.cast<float>());
  }
  if (!build_cloud) return;
  const bool bgr = !color.empty() && color.type() == CV_8UC3 && color.size() == gray.size();
  ScalarField confidence{"confidence", {}}, sigma{"sigma", {}};
  r.cloud_first.points.reserve(matches.size());
  r.cloud_first.colors.reserve(matches.size());
  for (const PixelMatch& m : matches) {
    r.cloud_first.points.push_back(geo.point_first(m.first.x, m.first.y, m.depth).cast<float>());
    if (bgr) {
      const cv::Vec3b c = color.at<cv::Vec3b>(m.first);
      r.cloud_first.colors.push_back({c[2], c[1], c[0]});
    } else {
      const std::uint8_t g = gray.at<std::uint8_t>(m.first);
      r.cloud_first.colors.push_back({g, g, g});
    }
    confidence.values.push_back(m.score);
    sigma.values.push_back(m.sigma);
  }
  r.cloud_first.scalars.push_back(std::move(confidence));
  r.cloud_first.scalars.push_back(std::move(sigma));
}

// The propagation's matches of level `level` as full-size matches (their first pixel on the
// full image's grid of every 2^level-th pixel), and back.
void scale_matches(std::vector<PixelMatch>& matches, int level, bool up) {
  const int f = 1 << level;
  for (PixelMatch& m : matches) {
    if (up) {
      m.first *= f;
      m.second *= f;
      m.second_px *= f;
    } else {
      m.first = {m.first.x / f, m.first.y / f};
      m.second_px /= f;
      m.second = {static_cast<int>(std::lround(m.second_px.x())), static_cast<int>(std::lround(m.second_px.y()))};
    }
  }
}

}  // namespace

PairInput keyframe_pair_input(const MapSnapshot& snapshot, const MapSnapshot::KeyframeView& a,
                              const MapSnapshot::KeyframeView& b, const PinholeCamera& camera,
                              std::shared_ptr<const RayTable> rays, bool with_color) {
  PairInput in{.gray_first = a.frame->gray,
               .valid_first = a.frame->valid_mask,
               .color_first = with_color ? a.frame->color : cv::Mat(),
               .gray_second = b.frame->gray,
               .valid_second = b.frame->valid_mask,
               .cam_first = camera,
               .cam_second = camera,
               .T_second_first = b.T_w_c.inverse() * a.T_w_c,
               .features_first = {},
               .known_points_first = {},
               .median_depth = 0.0,
               .rays_first = rays,
               .rays_second = rays,
               .build_cloud = false};
  const SE3d T_a_w = a.T_w_c.inverse();
  const auto& kps = a.frame->keypoints;
  for (std::size_t i = 0; i < kps.size(); ++i) {
    const LandmarkId id = i < a.landmarks.size() ? a.landmarks[i] : kNoId;
    const auto* lm = id == kNoId ? nullptr : snapshot.landmark(id);
    if (lm)
      in.known_points_first.push_back(T_a_w * lm->p_w);
    else
      in.features_first.push_back(kps[i]);
  }
  // The paper bounds the segment with the median depth of the second keyframe's map points.
  in.median_depth = keyframe_median_depth(snapshot, b).value_or(0.0);
  return in;
}

std::size_t retriangulate_samples(const PinholeCamera& camera, std::shared_ptr<const RayTable> rays,
                                  const SE3d& T_second_first, double median_depth, const DensifyConfig& config,
                                  std::vector<DepthSample>& samples, std::vector<Eigen::Vector2f>& second_px) {
  if (second_px.size() != samples.size() || !T_second_first.matrix().allFinite() || !(median_depth > 0.0)) {
    const std::size_t n = samples.size();
    samples.clear();
    second_px.clear();
    return n;
  }
  rays = rays_for(rays, camera);
  const PairGeometry geo(camera, camera, T_second_first, rays, rays);
  const DepthRange range = triangulation_depth_range(config, median_depth);
  const auto w = static_cast<std::uint32_t>(camera.width());
  std::size_t kept = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const DepthSample s = samples[i];
    const int x = static_cast<int>(s.pixel % w), y = static_cast<int>(s.pixel / w);
    const auto tri = geo.triangulate(x, y, second_px[i].cast<double>());
    if (check_triangulated(tri, range, config) != TriangulationCheck::kPass) continue;
    // The depth's sigma scales with depth^2 / baseline; the poses moved by a fraction of a pixel,
    // so the depth's change carries it.
    const double ratio = tri->depth / std::max(1e-12, static_cast<double>(s.depth));
    samples[kept] = {s.pixel, static_cast<float>(tri->depth), s.score, static_cast<float>(s.sigma * ratio * ratio)};
    second_px[kept] = second_px[i];
    ++kept;
  }
  const std::size_t removed = samples.size() - kept;
  samples.resize(kept);
  second_px.resize(kept);
  return removed;
}

PairResult densify_pair(const PairInput& in, const DensifyConfig& config, const Matcher& matcher) {
  config.check();
  PairResult r;
  try {
    const cv::Mat g1 = as_gray(in.gray_first), g2 = as_gray(in.gray_second);
    if (std::string why = check_input(in, g1, g2); !why.empty()) {
      r.reason = why;
      return r;
    }
    const double baseline = in.T_second_first.translation().norm();
    const auto median = median_depth_of(in);
    if (!median) {
      r.reason = "no depth range: median_depth is not set and there is no known point in front of the camera";
      return r;
    }
    if (!(baseline > 1e-9 * *median)) {
      r.reason = "zero baseline: the two keyframes are at the same position";
      return r;
    }
    // Largest parallax the search range allows (nearest depth, ray perpendicular to the
    // baseline); below gamma_0 no match can pass.
    const double max_parallax_deg = 2.0 * std::atan(0.5 * baseline / (config.depth_min_factor * *median)) * 180.0 / M_PI;
    if (max_parallax_deg < config.parallax_min_deg) {
      r.reason = "baseline too short: at most " + std::to_string(max_parallax_deg) + " deg of parallax, below parallax_min_deg " +
                 std::to_string(config.parallax_min_deg);
      return r;
    }
    const auto t0 = std::chrono::steady_clock::now();
    // The level the search and propagation run on (the input itself when match_level is 0).
    const int level = resolved_match_level(config, in.cam_first.width());
    const PinholeCamera lcam1 = in.cam_first.pyramid_level(level), lcam2 = in.cam_second.pyramid_level(level);
    auto given = [](const cv::Mat& g, const PinholeCamera& c) {
      return !g.empty() && g.type() == CV_8UC1 && g.cols == c.width() && g.rows == c.height();
    };
    const bool given1 = level > 0 && given(in.level_gray_first, lcam1);
    const bool given2 = level > 0 && given(in.level_gray_second, lcam2);
    const cv::Mat lg1 = given1 ? in.level_gray_first : pyramid_image(g1, level);
    const cv::Mat lg2 = given2 ? in.level_gray_second : pyramid_image(g2, level);
    const cv::Mat lv1 = given1 ? in.level_valid_first : pyramid_mask(in.valid_first, level);
    const cv::Mat lv2 = given2 ? in.level_valid_second : pyramid_mask(in.valid_second, level);
    if (!mask_ok(lv1, lg1) || !mask_ok(lv2, lg2)) {
      r.reason = "a level valid mask is not an 8-bit single-channel image of its level image's size";
      return r;
    }
    std::vector<cv::KeyPoint> features = in.features_first;
    pyramid_keypoints(features, level);
    const PairGeometry geo(lcam1, lcam2, in.T_second_first,
                           rays_for(level > 0 ? in.level_rays_first : in.rays_first, lcam1),
                           rays_for(level > 0 ? in.level_rays_second : in.rays_second, lcam2));
    const std::unique_ptr<PairMatcher> pm = matcher.prepare(lg1, lv1, lg2, lv2);
    if (!pm) {
      r.reason = "the matcher returned no pair matcher";
      return r;
    }
    const WindowTexture texture(lg1, config.window, lv1);
    const PairContext ctx(geo, *pm, config, *median, lv1, lv2, &texture);

    RejectCounts feature_counts, point_counts;
    std::vector<PixelMatch> seeds = densify_features(ctx, features, feature_counts);
    r.feature_matches = seeds.size();
    std::vector<PixelMatch> from_points = seeds_from_points(ctx, in.known_points_first, point_counts);
    seeds.insert(seeds.end(), from_points.begin(), from_points.end());
    r.feature_ms = ms_since(t0);

    const auto t1 = std::chrono::steady_clock::now();
    PropagationResult prop = propagate(ctx, std::move(seeds));
    r.seeds = prop.seeds;
    r.propagated = prop.propagated;
    r.summary = "features: " + feature_counts.summary() + "; map points: " + point_counts.summary() +
                "; propagation: " + prop.counts.summary();
    if (config.subpixel_refine) {
      RefineCounts rc;
      // Dropped matches leave the list; the seeds that are kept stay first.
      std::size_t seeds_kept = prop.seeds;
      if (level == 0) {
        refine_matches(ctx, g1, g2, prop.matches, rc, &seeds_kept);
      } else {
        // At full size, where the precision is: the refinement reads only the geometry, the
        // masks and the images (the full-size matcher is never prepared).
        const PairGeometry full_geo(in.cam_first, in.cam_second, in.T_second_first,
                                    rays_for(in.rays_first, in.cam_first), rays_for(in.rays_second, in.cam_second));
        const PairContext full_ctx(full_geo, *pm, config, *median, in.valid_first, in.valid_second);
        scale_matches(prop.matches, level, true);
        refine_matches(full_ctx, g1, g2, prop.matches, rc, &seeds_kept, RefineKernel::kAuto, 1 << level);
        scale_matches(prop.matches, level, false);
      }
      r.seeds = seeds_kept;
      r.propagated = prop.matches.size() - seeds_kept;
      r.summary += "; refinement: " + std::to_string(rc.refined) + " on the local plane, " +
                   std::to_string(rc.fronto_parallel) + " fronto-parallel, " + std::to_string(rc.kept) +
                   " kept unrefined (" + std::to_string(rc.masked) + " beside a masked pixel), " +
                   std::to_string(rc.dropped) + " dropped";
    }
    r.propagation_ms = ms_since(t1);
    if (prop.matches.empty()) {
      r.reason = "no seed: features " + feature_counts.summary() + "; map points " + point_counts.summary() +
                 " (textureless, specular or unrelated images?)";
      return r;
    }
    r.median_depth = *median;
    fill_result(r, prop.matches, geo, in.build_cloud ? pyramid_image(in.color_first, level) : cv::Mat(), lg1,
                in.build_cloud);
  } catch (const std::exception& e) {
    r = PairResult{};
    r.reason = std::string("pair failed: ") + e.what();
  }
  return r;
}

}  // namespace qdslam
