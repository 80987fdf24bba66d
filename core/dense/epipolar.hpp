// Two-view geometry of one keyframe pair for the densifier: per-pixel rays, the sampled epipolar
// segment of a pixel, and a cheap triangulation with its depth / parallax / reprojection checks.
//
// We do NOT rectify. Rectifying the keyframe pairs of a hand-held sweep degenerates as soon as the
// motion has a forward component (stereoRectify on a synthetic pair with a (-4.9, 0.2, -2.6) mm
// translation at ~70 mm depth gives a x40 zoom, which leaves most pairs unusable for a horizontal
// matcher, see shared/notes/dependencies.md). Instead, as in the paper, the search runs along the
// epipolar curves of the raw, distorted images: a pixel's ray is back-projected at a range of
// depths and projected into the other keyframe through the full distortion model, so distorted
// and unrectified images need no resampling and keep their original pixels and noise.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <opencv2/core.hpp>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"

namespace qdslam {

// Undistorted normalised coordinates (x/z, y/z) of every pixel centre of a camera, computed once
// (undistortion is iterative) and shared, read-only, by every pair of that camera.
class RayTable {
 public:
  explicit RayTable(const PinholeCamera& camera);

  int width() const { return width_; }
  int height() const { return height_; }
  // False where the distortion model has no preimage (pixel outside the lens' valid domain).
  bool valid(int x, int y) const { return ok_[index(x, y)] != 0; }
  Eigen::Vector2d normalized(int x, int y) const {
    const std::size_t i = index(x, y);
    return {xy_[2 * i], xy_[2 * i + 1]};
  }
  // Sub-pixel position: bilinear interpolation of the table (exact without distortion, and within
  // ~1e-6 of the Newton inverse for smooth lenses); nullopt outside the image or the valid domain.
  std::optional<Eigen::Vector2d> normalized(const Eigen::Vector2d& px) const;
  // True when the table was built for exactly these intrinsics.
  bool matches(const CameraIntrinsics& k) const;

 private:
  std::size_t index(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x);
  }
  CameraIntrinsics k_;
  bool distorted_ = false;
  int width_ = 0, height_ = 0;
  std::vector<double> xy_;
  std::vector<std::uint8_t> ok_;
};

// A triangulated match of an integer pixel of the first image with a sub-pixel position in the
// second.
struct Triangulated {
  double depth = 0.0;          // z in the first camera
  double parallax_deg = 0.0;   // angle between the two viewing rays at the point
  double reprojection_px = 0.0;  // distance of the second observation from the point's projection
  // How far the depth moves per pixel of the second observation along its epipolar line (depth
  // units per px, pinhole approximation at the point): what turns a match's image uncertainty
  // into a depth uncertainty. Large for short baselines and points far away.
  double depth_per_px = 0.0;
};

class PairGeometry {
 public:
  // T_second_first maps first-camera points to the second camera. The tables must have been built
  // for the respective cameras.
  PairGeometry(const PinholeCamera& first, const PinholeCamera& second, const SE3d& T_second_first,
               std::shared_ptr<const RayTable> rays_first, std::shared_ptr<const RayTable> rays_second);

  const PinholeCamera& first() const { return first_; }
  const PinholeCamera& second() const { return second_; }
  const RayTable& rays_first() const { return *rays_first_; }
  const RayTable& rays_second() const { return *rays_second_; }
  double baseline() const { return t_.norm(); }

  // Integer pixels of the second image along the epipolar curve of first-image pixel (x, y), for
  // depths in [depth_min, depth_max] (first-camera z), ordered from far to near. The ray is
  // sampled uniformly in inverse depth finely enough (<= 0.5 px) that, after rounding and
  // removing repeats, consecutive candidates are 8-neighbours; the curve goes through the
  // distortion model. `band_px` extends the segment by that many pixels beyond each end, along
  // the curve's end direction: the margin of the paper (10 px) for map-depth errors. Only pixels
  // at least `border` px inside the second image are returned.
  std::vector<cv::Point> epipolar_candidates(int x, int y, double depth_min, double depth_max, double band_px,
                                             int border) const;

  // First-camera point of pixel (x, y) at depth z.
  Eigen::Vector3d point_first(int x, int y, double z) const;
  // Projection (with distortion) of a first-camera point into the second image.
  std::optional<Eigen::Vector2d> project_second(const Eigen::Vector3d& p_first) const;

  // The epipolar curve of first pixel (x, y) linearised at depth z: the projection of that
  // point and the unit direction in which it moves as the depth decreases. nullopt at the epipole
  // (the ray points at the second camera) or when the point does not project.
  struct LocalLine {
    Eigen::Vector2d point;
    Eigen::Vector2d direction;
  };
  std::optional<LocalLine> local_line(int x, int y, double z) const;

  // Depth along the ray of first pixel (x, y) that best explains the second observation: the
  // first pixel is taken as exact (it is a pixel centre of the reference image), so this is the
  // point of that ray closest, in the second view, to the observed ray. nullopt when the rays are
  // parallel, a table has no ray there, or the point is not in front of both cameras.
  std::optional<Triangulated> triangulate(int x, int y, const Eigen::Vector2d& second_px) const;

 private:
  PinholeCamera first_, second_;
  Eigen::Matrix3d R_;  // rotation of T_second_first
  Eigen::Vector3d t_;  // translation of T_second_first
  Eigen::Vector3d center_second_in_first_;
  std::shared_ptr<const RayTable> rays_first_, rays_second_;
};

}  // namespace qdslam
