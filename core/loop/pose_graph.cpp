// Sim3 pose graph with Ceres (see pose_graph.hpp).
#include "core/loop/pose_graph.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>
#include <array>
#include <cmath>

namespace qdslam {
namespace {

// Vertex parameters: an Eigen quaternion (x, y, z, w), the translation and the log of the scale.
struct Vertex {
  std::array<double, 4> q{0, 0, 0, 1};
  std::array<double, 3> t{0, 0, 0};
  double log_s = 0;
};

Vertex to_vertex(const Sim3& S) {
  Vertex v;
  const Eigen::Quaterniond q(S.R);
  v.q = {q.x(), q.y(), q.z(), q.w()};
  v.t = {S.t.x(), S.t.y(), S.t.z()};
  v.log_s = std::log(S.s);
  return v;
}

Sim3 from_vertex(const Vertex& v) {
  Sim3 S;
  S.R = Eigen::Quaterniond(v.q[3], v.q[0], v.q[1], v.q[2]).normalized().toRotationMatrix();
  S.t = Eigen::Vector3d(v.t[0], v.t[1], v.t[2]);
  S.s = std::exp(v.log_s);
  return S;
}

struct EdgeResidual {
  explicit EdgeResidual(const Sim3& measured) {
    const Sim3 inv = measured.inverse();
    q_inv = Eigen::Quaterniond(inv.R);
    R_inv = inv.R;
    t_m = measured.t;
    log_s_m = std::log(measured.s);
    s_m = measured.s;
  }

  // E = M^-1 * S_i * S_j^-1 with S_i * S_j^-1 = (s_i/s_j, R_i R_j^T, t_i - (s_i/s_j) R_i R_j^T t_j),
  // so E = (s/s_m, R_m^T R, R_m^T (t - t_m) / s_m).
  template <class T>
  bool operator()(const T* qi, const T* ti, const T* si, const T* qj, const T* tj, const T* sj, T* r) const {
    using Q = Eigen::Quaternion<T>;
    using V3 = Eigen::Matrix<T, 3, 1>;
    const Q Qi(qi[3], qi[0], qi[1], qi[2]);
    const Q Qj(qj[3], qj[0], qj[1], qj[2]);
    const Q Qrel = Qi * Qj.conjugate();
    const T s_rel = ceres::exp(si[0] - sj[0]);
    const V3 t_rel = V3(ti[0], ti[1], ti[2]) - s_rel * (Qrel * V3(tj[0], tj[1], tj[2]));
    const Q Qe = q_inv.cast<T>() * Qrel;
    const V3 te = (R_inv.cast<T>() * (t_rel - t_m.cast<T>())) / T(s_m);
    // Angle-axis of the rotation error via the quaternion (the shorter way round).
    const T sign = Qe.w() < T(0) ? T(-1) : T(1);
    const T quat[4] = {sign * Qe.w(), sign * Qe.x(), sign * Qe.y(), sign * Qe.z()};
    T aa[3];
    ceres::QuaternionToAngleAxis(quat, aa);
    r[0] = aa[0];
    r[1] = aa[1];
    r[2] = aa[2];
    r[3] = te.x();
    r[4] = te.y();
    r[5] = te.z();
    r[6] = si[0] - sj[0] - T(log_s_m);
    return true;
  }

  Eigen::Quaterniond q_inv;
  Eigen::Matrix3d R_inv;
  Eigen::Vector3d t_m;
  double log_s_m = 0, s_m = 1;
};

}  // namespace

PoseGraphReport optimise_pose_graph(std::unordered_map<KeyframeId, Sim3>& S_c_w,
                                    const std::vector<PoseGraphEdge>& edges, const std::set<KeyframeId>& fixed,
                                    int iterations) {
  PoseGraphReport rep;
  std::unordered_map<KeyframeId, Vertex> vertex;
  vertex.reserve(S_c_w.size());
  for (const auto& [id, S] : S_c_w) vertex.emplace(id, to_vertex(S));
  rep.vertices = static_cast<int>(vertex.size());
  bool any_fixed = false;
  for (KeyframeId f : fixed) any_fixed = any_fixed || vertex.count(f);
  if (!any_fixed) {
    rep.message = "pose graph: no fixed vertex";
    return rep;
  }

  ceres::Problem problem;
  for (const PoseGraphEdge& e : edges) {
    auto a = vertex.find(e.i), b = vertex.find(e.j);
    if (a == vertex.end() || b == vertex.end() || e.i == e.j) continue;
    auto* cost = new ceres::AutoDiffCostFunction<EdgeResidual, 7, 4, 3, 1, 4, 3, 1>(new EdgeResidual(e.S_ij));
    problem.AddResidualBlock(cost, nullptr, a->second.q.data(), a->second.t.data(), &a->second.log_s,
                             b->second.q.data(), b->second.t.data(), &b->second.log_s);
    ++rep.edges;
  }
  if (rep.edges == 0) {
    rep.message = "pose graph: no edges";
    return rep;
  }
  for (auto& [id, v] : vertex) {
    if (!problem.HasParameterBlock(v.q.data())) continue;
    problem.SetManifold(v.q.data(), new ceres::EigenQuaternionManifold);
    if (fixed.count(id)) {
      problem.SetParameterBlockConstant(v.q.data());
      problem.SetParameterBlockConstant(v.t.data());
      problem.SetParameterBlockConstant(&v.log_s);
    }
  }
  ceres::Solver::Options o;
  o.max_num_iterations = iterations;
  o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  o.num_threads = 1;  // deterministic
  o.minimizer_progress_to_stdout = false;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  rep.iterations = static_cast<int>(summary.iterations.size());
  rep.initial_cost = summary.initial_cost;
  rep.final_cost = summary.final_cost;
  rep.ok = summary.IsSolutionUsable();
  rep.message = summary.BriefReport();
  if (rep.ok)
    for (auto& [id, S] : S_c_w) S = from_vertex(vertex.at(id));
  return rep;
}

}  // namespace qdslam
