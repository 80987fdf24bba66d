// Rigid and similarity transforms and stamped trajectories.
// Notation (DESIGN.md rule 7): T_w_c maps camera points to world points, p_w = T_w_c * p_c.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

namespace qdslam {

using SE3d = Eigen::Isometry3d;

// Similarity transform p' = s * R * p + t.
struct Sim3 {
  double s = 1.0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return s * (R * p) + t; }
  Sim3 operator*(const Sim3& o) const { return {s * o.s, R * o.R, s * (R * o.t) + t}; }
  Sim3 inverse() const {
    const Eigen::Matrix3d Rt = R.transpose();
    return {1.0 / s, Rt, -(Rt * t) / s};
  }
  Eigen::Matrix4d matrix() const {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = s * R;
    m.topRightCorner<3, 1>() = t;
    return m;
  }
  // Applies the similarity to a camera pose T_w_c: rotation R*R_w_c, centre s*R*c + t.
  SE3d apply(const SE3d& T_w_c) const {
    SE3d out = SE3d::Identity();
    out.linear() = R * T_w_c.linear();
    out.translation() = (*this) * Eigen::Vector3d(T_w_c.translation());
    return out;
  }
};

// A rigid transform as a similarity of scale 1.
inline Sim3 to_sim3(const SE3d& T) { return {1.0, T.linear(), T.translation()}; }

// The rigid camera pose of a similarity world -> camera: the same orientation, the translation in
// the world's scale.
inline SE3d to_se3(const Sim3& S) {
  SE3d T = SE3d::Identity();
  T.linear() = S.R;
  T.translation() = S.t / S.s;
  return T;
}

struct StampedPose {
  double timestamp = 0.0;  // seconds
  SE3d T_w_c = SE3d::Identity();
};

using Trajectory = std::vector<StampedPose>;

}  // namespace qdslam
