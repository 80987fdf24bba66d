// Keypoints bucketed on a uniform grid in undistorted, focal-scaled image coordinates, so that a
// search along an epipolar line visits only the cells the line's band crosses instead of every
// keypoint of the image. Used by new-landmark triangulation (landmark_creation.cpp), which tests
// every unmatched keypoint of one keyframe against the unmatched keypoints of another.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace qdslam {

class EpipolarBuckets {
 public:
  struct Point {
    double u = 0, v = 0;  // focal-scaled undistorted coordinates (f * x/z, f * y/z)
    double band2 = 0;     // squared accepted distance from the line, same units
    int index = -1;       // caller's keypoint index
  };

  // `points` in any order; `min_cell` is the smallest bucket size in the same units (about pixels):
  // buckets are sized to hold about three points each.
  explicit EpipolarBuckets(std::vector<Point> points, double min_cell = 8.0);

  // Every point whose squared distance to the line a*u + b*v + c = 0 is at most its band2, in
  // bucket order (not index order); `out` is cleared first. Exact: the same set as testing every
  // point, which tests/mapping/epipolar_buckets_test.cpp checks.
  void near_line(const Eigen::Vector3d& line, std::vector<const Point*>& out) const;

  std::size_t size() const { return points_.size(); }

 private:
  std::vector<Point> points_;    // sorted by cell
  std::vector<int> cell_start_;  // cols_*rows_ + 1 offsets into points_
  double u0_ = 0, v0_ = 0, cell_ = 16.0, max_band_ = 0;
  int cols_ = 1, rows_ = 1;
};

}  // namespace qdslam
