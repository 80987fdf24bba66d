// Keypoints indexed for searches along epipolar lines, so that a search visits only the keypoints
// near its line instead of every keypoint of the image. Used by new-landmark triangulation
// (landmark_creation.cpp), which tests every unmatched keypoint of one keyframe against the
// unmatched keypoints of another.
//
// Two indexes, one query:
// - Given the epipole (every line of a keyframe pair passes through it), the points are binned by
//   the angle, seen from the epipole, of the lines that can come near them: a point at distance r
//   with band b is near exactly the lines within asin(b / r) of its own direction. A query is then
//   one angle, one bin and the few points whose angular interval overlaps it.
//   Points within about ten bands of the epipole are tested for every line.
// - Without an epipole (or with one at or near infinity, whose angles would lose the precision the
//   bins need), a uniform grid in image coordinates: a query walks the cells the line's band crosses.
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

  // `points` in any order; `min_cell` is the smallest grid cell in the same units (about pixels):
  // cells are sized to hold about three points each.
  explicit EpipolarBuckets(std::vector<Point> points, double min_cell = 8.0);
  // With the epipole (homogeneous, same coordinates) that the lines passed to near_line go
  // through. A line that does not (by more than a rounding error) is answered by testing every
  // point: still exact, only slower.
  EpipolarBuckets(std::vector<Point> points, const Eigen::Vector3d& epipole, double min_cell = 8.0);

  // Every point whose squared distance to the line a*u + b*v + c = 0 is at most its band2, in no
  // particular order; `out` is cleared first. Exact: the same set as testing every point, which
  // tests/mapping/epipolar_buckets_test.cpp checks for both indexes.
  void near_line(const Eigen::Vector3d& line, std::vector<const Point*>& out) const;

  std::size_t size() const { return points_.size(); }
  // Whether queries use the epipole's angular bins (false: the grid).
  bool angular() const { return angular_; }

 private:
  void build_grid(double min_cell);
  bool build_angular(const Eigen::Vector3d& epipole);
  void grid_near_line(double nx, double ny, double c, std::vector<const Point*>& out) const;

  std::vector<Point> points_;  // grid: sorted by cell; angular: in the given order

  // Grid.
  std::vector<int> cell_start_;  // cols_*rows_ + 1 offsets into points_
  double u0_ = 0, v0_ = 0, cell_ = 16.0, max_band_ = 0;
  int cols_ = 1, rows_ = 1;

  // Angular bins over s = (angle - start_) folded into [0, pi): bins_ of width bin_width_ from
  // s_lo_; circular_ when the angles cover most of the half turn (bin indices then wrap).
  bool angular_ = false, circular_ = false;
  double eu_ = 0, ev_ = 0;  // the epipole
  double start_ = 0, s_lo_ = 0, bin_width_ = 1;
  int bins_ = 0;
  std::vector<int> bin_start_;  // bins_ + 1 offsets into bin_items_
  std::vector<int> bin_items_;  // indices into points_
  std::vector<int> always_;     // points near the epipole: tested for every line
};

}  // namespace qdslam
