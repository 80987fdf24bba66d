// Pinhole camera with OpenCV's radial-tangential (plumb_bob) distortion k1 k2 p1 p2 k3.
// Pixel convention: OpenCV's (pixel centres at integer coordinates, origin top-left).
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <string>

namespace qdslam {

struct CameraIntrinsics {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  // OpenCV order: k1, k2, p1, p2, k3.
  std::array<double, 5> dist{0, 0, 0, 0, 0};

  bool has_distortion() const;
};

class PinholeCamera {
 public:
  // Throws InputError (naming the value) when sizes or focal lengths are not positive / finite or
  // the principal point or a distortion coefficient is not finite.
  explicit PinholeCamera(const CameraIntrinsics& k);

  const CameraIntrinsics& intrinsics() const { return k_; }
  int width() const { return k_.width; }
  int height() const { return k_.height; }
  // The 3x3 matrix K = [fx 0 cx; 0 fy cy; 0 0 1].
  Eigen::Matrix3d camera_matrix() const;

  // Normalised undistorted (x/z, y/z) -> distorted normalised coordinates.
  Eigen::Vector2d distort(const Eigen::Vector2d& xn) const;
  // Inverse of distort() (Newton's method with the analytic Jacobian); nullopt if it does not
  // converge or lands where the distortion folds over (not a physical preimage).
  std::optional<Eigen::Vector2d> undistort(const Eigen::Vector2d& xd) const;
  // d distort / d xn.
  Eigen::Matrix2d distort_jacobian(const Eigen::Vector2d& xn) const;

  // Camera point -> pixel (with distortion). nullopt when z <= 0.
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& p_c) const;
  // d pixel / d p_c, analytic; p_c.z() must be > 0.
  Eigen::Matrix<double, 2, 3> project_jacobian(const Eigen::Vector3d& p_c) const;
  // Pixel -> ray direction (x, y, 1) in the camera frame; nullopt if undistortion fails.
  std::optional<Eigen::Vector3d> unproject(const Eigen::Vector2d& px) const;

  // True when px rounds to a pixel at least `border` pixels inside the image (pixel i spans
  // [i - 0.5, i + 0.5)).
  bool in_image(const Eigen::Vector2d& px, double border = 0.0) const;

  // The same camera for the image resized to `width` x `height` (cv::resize's pixel-centre
  // convention: x' = (x + 0.5) w' / w - 0.5); the distortion, in normalised coordinates, stays.
  PinholeCamera resized(int width, int height) const;
  // The same camera for the image halved `level` times by cv::pyrDown, whose pixel x' is centred
  // on pixel 2x' of the larger image (x' = x / 2, size (w + 1) / 2): unlike resized(), a pixel of
  // the level is a pixel of the full image, which the coarse-to-fine densification relies on.
  PinholeCamera pyramid_level(int level) const;

 private:
  CameraIntrinsics k_;
};

}  // namespace qdslam
