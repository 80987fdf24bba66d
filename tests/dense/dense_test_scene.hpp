// Known-answer scenes for the densifier tests: a randomly textured world plane z = 0 seen by
// pinhole cameras, each view rendered exactly by the plane's homography (cv::warpPerspective of
// the texture), plus a small map (keyframes, landmarks on the plane) built from such views.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"

namespace qdslam::test {

inline CameraIntrinsics test_intrinsics(int width = 320, int height = 240, double f = 300.0) {
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx = k.fy = f;
  k.cx = (width - 1) / 2.0 + 0.3;
  k.cy = (height - 1) / 2.0 - 0.2;
  return k;
}

// A camera at `center` looking down (-z world) at the plane, tilted by `tilt_deg` about its x axis.
inline SE3d looking_down(const Eigen::Vector3d& center, double tilt_deg = 0.0) {
  SE3d T = SE3d::Identity();
  const Eigen::Matrix3d down = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  T.linear() = down * Eigen::AngleAxisd(tilt_deg * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  T.translation() = center;
  return T;
}

class PlaneScene {
 public:
  // Texture covering [-extent, extent]^2 mm at `px_per_mm`, white noise blurred by `blur_px`
  // texture pixels; `flat` gives a uniform grey plane (textureless), `flat_disc_mm` a uniform grey
  // disc of that radius around the world origin in the textured plane.
  explicit PlaneScene(const CameraIntrinsics& k, double extent = 120.0, double px_per_mm = 8.0, double blur_px = 2.5,
                      bool flat = false, unsigned seed = 7, double flat_disc_mm = 0.0)
      : k_(k), scale_(px_per_mm), extent_(extent) {
    const int n = static_cast<int>(std::lround(2.0 * extent * px_per_mm));
    texture_ = cv::Mat(n, n, CV_32F);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0.0f, 255.0f);
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) texture_.at<float>(y, x) = flat ? 128.0f : u(rng);
    if (!flat) {
      cv::GaussianBlur(texture_, texture_, cv::Size(0, 0), blur_px);
      cv::normalize(texture_, texture_, 20, 235, cv::NORM_MINMAX);
    }
    if (flat_disc_mm > 0.0)
      cv::circle(texture_, cv::Point(n / 2, n / 2), static_cast<int>(std::lround(flat_disc_mm * px_per_mm)),
                 cv::Scalar(128.0), cv::FILLED);
  }

  // Texture pixel -> image pixel homography of camera T_w_c.
  cv::Matx33d homography(const SE3d& T_w_c) const {
    const SE3d T_c_w = T_w_c.inverse();
    Eigen::Matrix3d M;
    M.col(0) = T_c_w.linear().col(0);
    M.col(1) = T_c_w.linear().col(1);
    M.col(2) = T_c_w.translation();
    Eigen::Matrix3d K;
    K << k_.fx, 0, k_.cx, 0, k_.fy, k_.cy, 0, 0, 1;
    Eigen::Matrix3d A_inv;  // texture pixel -> world (X, Y, 1)
    A_inv << 1.0 / scale_, 0, -extent_, 0, 1.0 / scale_, -extent_, 0, 0, 1;
    // Texture pixel centres are at integer coordinates: pixel i covers world X = i / scale - extent.
    const Eigen::Matrix3d H = K * M * A_inv;
    cv::Matx33d h;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) h(r, c) = H(r, c);
    return h;
  }

  // 8-bit grey view with Gaussian noise of `noise` grey levels.
  cv::Mat render(const SE3d& T_w_c, double noise = 1.0, unsigned seed = 1) const {
    cv::Mat f;
    cv::warpPerspective(texture_, f, cv::Mat(homography(T_w_c)), cv::Size(k_.width, k_.height), cv::INTER_LINEAR,
                        cv::BORDER_CONSTANT, cv::Scalar(0));
    if (noise > 0.0) {
      cv::Mat n(f.size(), CV_32F);
      cv::setRNGSeed(static_cast<int>(seed));
      cv::randn(n, 0.0, noise);
      f += n;
    }
    cv::Mat g;
    f.convertTo(g, CV_8U);
    return g;
  }

  // Depth (camera z) of the plane through pixel (x, y); <= 0 when the ray misses it.
  double depth(const SE3d& T_w_c, double x, double y) const {
    const Eigen::Vector3d ray_c((x - k_.cx) / k_.fx, (y - k_.cy) / k_.fy, 1.0);
    const Eigen::Vector3d ray_w = T_w_c.linear() * ray_c;
    const double c_z = T_w_c.translation().z();
    if (std::abs(ray_w.z()) < 1e-12) return -1.0;
    return -c_z / ray_w.z();
  }

  const CameraIntrinsics& intrinsics() const { return k_; }

 private:
  CameraIntrinsics k_;
  double scale_, extent_;
  cv::Mat texture_;
};

// Keypoints on a regular grid (every `step` px, away from the border).
inline std::vector<cv::KeyPoint> grid_keypoints(int width, int height, int step, int border = 12) {
  std::vector<cv::KeyPoint> kps;
  for (int y = border; y < height - border; y += step)
    for (int x = border; x < width - border; x += step) kps.emplace_back(cv::Point2f(x, y), 7.0f);
  return kps;
}

// A map of keyframes at `centers` (looking down at the plane, tilted) whose first keypoints are
// landmarks on the plane (exact), the rest unmatched grid keypoints.
inline std::shared_ptr<Map> plane_map(const PlaneScene& scene, const std::vector<SE3d>& poses, int landmark_count = 60) {
  auto map = std::make_shared<Map>();
  const CameraIntrinsics& k = scene.intrinsics();
  const PinholeCamera cam(k);
  std::vector<Eigen::Vector3d> landmarks;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-15.0, 15.0);
  for (int i = 0; i < landmark_count; ++i) landmarks.emplace_back(u(rng), u(rng), 0.0);
  std::vector<LandmarkId> ids;
  std::vector<KeyframeId> kf_ids;
  std::vector<std::vector<int>> kp_of;  // per keyframe, keypoint index of each landmark or -1
  for (std::size_t f = 0; f < poses.size(); ++f) {
    auto fd = std::make_shared<FrameData>();
    fd->frame_index = f;
    fd->width = k.width;
    fd->height = k.height;
    fd->gray = scene.render(poses[f], 1.0, static_cast<unsigned>(f + 1));
    std::vector<int> kp(landmarks.size(), -1);
    for (std::size_t l = 0; l < landmarks.size(); ++l) {
      const auto px = cam.project(poses[f].inverse() * landmarks[l]);
      if (!px || !cam.in_image(*px, 12)) continue;
      kp[l] = static_cast<int>(fd->keypoints.size());
      fd->keypoints.emplace_back(cv::Point2f(static_cast<float>(px->x()), static_cast<float>(px->y())), 7.0f);
    }
    for (const auto& g : grid_keypoints(k.width, k.height, 20)) fd->keypoints.push_back(g);
    kf_ids.push_back(map->add_keyframe(fd, poses[f]));
    kp_of.push_back(kp);
  }
  for (std::size_t l = 0; l < landmarks.size(); ++l) {
    const LandmarkId id = map->add_landmark(landmarks[l], kf_ids[0]);
    for (std::size_t f = 0; f < poses.size(); ++f)
      if (kp_of[f][l] >= 0) map->add_observation(id, kf_ids[f], kp_of[f][l]);
  }
  for (KeyframeId id : kf_ids) map->update_covisibility(id);
  return map;
}

}  // namespace qdslam::test
