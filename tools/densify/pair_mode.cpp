// qdslam-densify pair: one stereo pair of raw (unrectified, possibly distorted) images. The depth
// range of the epipolar search comes from ORB matches between the two images, triangulated with
// the given relative pose (or from --median-depth).
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/postprocess.hpp"
#include "core/features/matching.hpp"
#include "core/features/orb_extractor.hpp"
#include "core/geometry/triangulation.hpp"
#include "core/image/preprocess.hpp"
#include "core/io/calibration.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "core/io/stereo_pair.hpp"
#include "densify_modes.hpp"

namespace qdslam::densify_tool {

namespace fs = std::filesystem;

void write_cloud(const std::string& path, const PointCloud& cloud) {
  const std::string ext = fs::path(path).extension().string();
  if (ext == ".ply") {
    write_ply(path, cloud);
  } else if (ext == ".pcd") {
    write_pcd(path, cloud);
  } else {
    throw IoError("output '" + path + "': the extension must be .ply or .pcd");
  }
}

SystemConfig load_config_or_default(const std::string& path) {
  return path.empty() ? SystemConfig{} : load_system_config(path);
}

namespace {

cv::Mat read_image(const std::string& path) {
  cv::Mat img = cv::imread(path, cv::IMREAD_COLOR);
  if (img.empty()) throw IoError("cannot read image '" + path + "'");
  return img;
}

void check_size(const CameraIntrinsics& k, const cv::Mat& img, const std::string& calib, const std::string& image) {
  if (k.width != img.cols || k.height != img.rows) {
    throw InputError("calibration '" + calib + "' is for " + std::to_string(k.width) + "x" + std::to_string(k.height) +
                     " images but '" + image + "' is " + std::to_string(img.cols) + "x" + std::to_string(img.rows));
  }
}

struct SparseMatches {
  std::vector<Eigen::Vector3d> points_left;  // triangulated, left-camera coordinates
  std::vector<bool> matched;                 // per left keypoint
};

// ORB matches between the two images that triangulate in front of both cameras with a small
// reprojection error under the given pose: the depth range of the dense search.
SparseMatches triangulate_orb_matches(const FrameFeatures& fl, const FrameFeatures& fr, const PinholeCamera& cl,
                                      const PinholeCamera& cr, const SE3d& T_r_l) {
  SparseMatches out;
  out.matched.assign(fl.keypoints.size(), false);
  MatchOptions mo;
  mo.ratio = 0.8;
  const auto matches = match_brute_force(fl.keypoints, fl.descriptors, fr.keypoints, fr.descriptors, mo);
  for (const auto& m : matches) {
    const auto& kl = fl.keypoints[static_cast<std::size_t>(m.query)];
    const auto& kr = fr.keypoints[static_cast<std::size_t>(m.train)];
    const auto rl = cl.unproject({kl.pt.x, kl.pt.y});
    const auto rr = cr.unproject({kr.pt.x, kr.pt.y});
    if (!rl || !rr) continue;
    const auto p = triangulate_dlt(SE3d::Identity(), T_r_l, rl->head<2>(), rr->head<2>());
    if (!p || (*p).z() <= 0 || (T_r_l * *p).z() <= 0) continue;
    const auto pl = cl.project(*p);
    const auto pr = cr.project(T_r_l * *p);
    if (!pl || !pr) continue;
    if ((*pl - Eigen::Vector2d(kl.pt.x, kl.pt.y)).norm() > 2.0 || (*pr - Eigen::Vector2d(kr.pt.x, kr.pt.y)).norm() > 2.0)
      continue;
    out.points_left.push_back(*p);
    out.matched[static_cast<std::size_t>(m.query)] = true;
  }
  return out;
}

}  // namespace

int run_pair(const PairOptions& opt) {
  const SystemConfig config = load_config_or_default(opt.config);
  set_log_level(config.log_level);
  StereoPair pair;
  if (!opt.hamlyn.empty()) {
    pair = load_hamlyn_pair(opt.hamlyn);
  } else {
    pair.left = read_image(opt.left);
    pair.right = read_image(opt.right);
    pair.left_path = opt.left;
    pair.right_path = opt.right;
    pair.left_intrinsics = read_calibration(opt.calib_left);
    pair.right_intrinsics = read_calibration(opt.calib_right);
    check_size(pair.left_intrinsics, pair.left, opt.calib_left, opt.left);
    check_size(pair.right_intrinsics, pair.right, opt.calib_right, opt.right);
    pair.T_r_l = read_rigid_4x4(opt.pose);
  }
  const PinholeCamera cam_l(pair.left_intrinsics), cam_r(pair.right_intrinsics);

  const Preprocessor pre(config.preprocess);
  const PreprocessedFrame left = pre.process(pair.left);
  const PreprocessedFrame right = pre.process(pair.right);
  // Features avoid highlights by the wider margin, the matcher by their halo (as in a SLAM run).
  cv::Mat features_left = left.valid_mask.clone(), valid_left = left.dense_valid_mask.clone();
  if (opt.use_mask && !pair.mask.empty()) {
    cv::bitwise_and(features_left, pair.mask, features_left);
    cv::bitwise_and(valid_left, pair.mask, valid_left);
  }

  const OrbExtractor orb(config.features);
  const FrameFeatures fl = orb.extract(left.gray, features_left);
  const FrameFeatures fr = orb.extract(right.gray, right.valid_mask);
  const SparseMatches sparse = triangulate_orb_matches(fl, fr, cam_l, cam_r, pair.T_r_l);
  log().info("{} / {} ORB features, {} triangulated matches", fl.keypoints.size(), fr.keypoints.size(),
             sparse.points_left.size());

  std::vector<cv::KeyPoint> unmatched;
  for (std::size_t i = 0; i < fl.keypoints.size(); ++i)
    if (!sparse.matched[i]) unmatched.push_back(fl.keypoints[i]);
  const PairInput in{.gray_first = left.gray,
                     .valid_first = valid_left,
                     .color_first = pair.left.channels() == 3 ? pair.left : cv::Mat(),
                     .gray_second = right.gray,
                     .valid_second = right.dense_valid_mask,
                     .cam_first = cam_l,
                     .cam_second = cam_r,
                     .T_second_first = pair.T_r_l,
                     .features_first = std::move(unmatched),
                     .known_points_first = sparse.points_left,
                     .median_depth = opt.median_depth,
                     .rays_first = nullptr,
                     .rays_second = nullptr};

  PluginRegistry& registry = PluginRegistry::instance();
  MatcherSettings ms;
  ms.window = config.densify.window;
  const auto matcher = registry.create_matcher(config.densify.matcher, ms, config.densify.matcher_params);
  const auto t0 = std::chrono::steady_clock::now();
  const PairResult result = densify_pair(in, config.densify, *matcher);
  const double pair_ms = ms_since(t0);
  if (result.cloud_first.empty()) {
    std::cerr << "qdslam-densify pair: no points: " << result.reason << "\n";
  }
  PointCloud cloud = result.cloud_first;
  PostprocessStats post;
  if (!opt.no_postprocess && !cloud.empty()) {
    const PostProcessor pp(config.postprocess, registry);
    cloud = pp.process(cloud, &post);
  }
  write_cloud(opt.output, cloud);

  nlohmann::json j;
  j["left"] = pair.left_path;
  j["right"] = pair.right_path;
  j["matcher"] = config.densify.matcher;
  j["orb_matches_triangulated"] = sparse.points_left.size();
  j["feature_matches"] = result.feature_matches;
  j["seeds"] = result.seeds;
  j["propagated"] = result.propagated;
  j["matched_points"] = result.cloud_first.size();
  j["points"] = cloud.size();
  j["outliers_removed"] = post.outliers_removed;
  j["feature_ms"] = result.feature_ms;
  j["propagation_ms"] = result.propagation_ms;
  j["pair_ms"] = pair_ms;
  j["postprocess_ms"] = post.total_ms;
  if (!result.reason.empty()) j["reason"] = result.reason;
  if (!cloud.empty()) {
    std::vector<float> z;
    z.reserve(cloud.size());
    for (const auto& p : cloud.points) z.push_back(p.z());
    std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
    j["median_depth"] = z[z.size() / 2];
  }
  if (!opt.json.empty()) std::ofstream(opt.json) << j.dump(2) << "\n";
  std::cout << "pair: " << result.seeds << " seeds, " << result.propagated << " propagated, " << cloud.size()
            << " points in " << pair_ms << " ms (+" << post.total_ms << " ms post-processing) -> " << opt.output << "\n";
  return 0;
}

}  // namespace qdslam::densify_tool
