// Local and global bundle adjustment: the window, the solver (ours or Ceres), the outlier pruning
// (see bundle_adjustment.hpp).
#include "core/mapping/bundle_adjustment.hpp"

#include <ceres/ceres.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <set>

#include "core/base/log.hpp"
#include "core/geometry/so3.hpp"
#include "core/mapping/schur_solver.hpp"

namespace qdslam {
namespace detail {

namespace {
// Right Jacobian of SO(3): R(w + d) ~ R(w) exp(Jr(w) d).
Eigen::Matrix3d right_jacobian(const Eigen::Vector3d& w) {
  const So3Coefficients k = so3_coefficients(w);
  const Eigen::Matrix3d W = skew(w);
  return Eigen::Matrix3d::Identity() - k.b * W + k.c * (W * W);
}
}  // namespace

bool ba_residual_rotated(const Eigen::Matrix3d& R, const Eigen::Matrix3d* Jr, const double* pose, const double* point,
                         double xn_x, double xn_y, double fx, double fy, double sigma, double* residual,
                         double* J_pose, double* J_point) {
  const Eigen::Map<const Eigen::Vector3d> w(pose), t(pose + 3), p_w(point);
  const Eigen::Vector3d pc = R * p_w + t;
  if (!(pc.z() > 0)) return false;
  const double iz = 1.0 / pc.z();
  const double x = pc.x() * iz, y = pc.y() * iz;
  const double ax = fx / sigma, ay = fy / sigma;
  residual[0] = ax * (x - xn_x);
  residual[1] = ay * (y - xn_y);
  if (!std::isfinite(residual[0]) || !std::isfinite(residual[1])) return false;
  if (!J_pose && !J_point) return true;
  Eigen::Matrix<double, 2, 3> Jpi;
  Jpi << ax * iz, 0, -ax * x * iz, 0, ay * iz, -ay * y * iz;
  const Eigen::Matrix<double, 2, 3> Jp = Jpi * R;  // d r / d p_w
  if (J_point) {
    Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> Jl(J_point);
    Jl = Jp;
  }
  if (J_pose) {
    Eigen::Map<Eigen::Matrix<double, 2, 6, Eigen::RowMajor>> J(J_pose);
    J.leftCols<3>() = -Jp * skew(p_w) * (Jr ? *Jr : right_jacobian(w));
    J.rightCols<3>() = Jpi;
  }
  return true;
}

bool ba_residual(const double* pose, const double* point, double xn_x, double xn_y, double fx, double fy,
                 double sigma, double* residual, double* J_pose, double* J_point) {
  const Eigen::Matrix3d R = so3_exp(Eigen::Vector3d(pose[0], pose[1], pose[2]));
  return ba_residual_rotated(R, nullptr, pose, point, xn_x, xn_y, fx, fy, sigma, residual, J_pose, J_point);
}

}  // namespace detail

namespace {

// R(w) and its right Jacobian for one pose block at the rotation vector they were last computed
// for. Ceres evaluates every residual of a window at the same parameters, so each pose's rotation
// is computed once per evaluation instead of once per residual (two sin/cos pairs and two 3x3
// products per residual otherwise, a noticeable share of local mapping); the values are what the
// uncached path computes from the same inputs, so results are bit-for-bit the same. Not
// thread-safe: used only when the solver runs on one thread.
struct PoseRotationCache {
  double w[3] = {std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0};
  bool has_jacobian = false;
  Eigen::Matrix3d R, Jr;
  const Eigen::Matrix3d& rotation(const double* pose) {
    if (!(pose[0] == w[0] && pose[1] == w[1] && pose[2] == w[2])) {  // NaN never matches: first use
      std::copy(pose, pose + 3, w);
      R = so3_exp(Eigen::Vector3d(pose[0], pose[1], pose[2]));
      has_jacobian = false;
    }
    return R;
  }
  const Eigen::Matrix3d& jacobian() {  // after rotation(), at the same w
    if (!has_jacobian) {
      Jr = detail::right_jacobian(Eigen::Vector3d(w[0], w[1], w[2]));
      has_jacobian = true;
    }
    return Jr;
  }
};

class ReprojectionCost final : public ceres::SizedCostFunction<2, 6, 3> {
 public:
  ReprojectionCost(const Eigen::Vector2d& xn, double fx, double fy, double sigma, PoseRotationCache* cache)
      : xn_(xn), fx_(fx), fy_(fy), sigma_(sigma), cache_(cache) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    // Returning false for a point pushed behind the camera makes Ceres reject that step.
    double* J_pose = jacobians ? jacobians[0] : nullptr;
    double* J_point = jacobians ? jacobians[1] : nullptr;
    if (!cache_)
      return detail::ba_residual(parameters[0], parameters[1], xn_.x(), xn_.y(), fx_, fy_, sigma_, residuals, J_pose,
                                 J_point);
    const Eigen::Matrix3d& R = cache_->rotation(parameters[0]);
    return detail::ba_residual_rotated(R, J_pose ? &cache_->jacobian() : nullptr, parameters[0], parameters[1],
                                       xn_.x(), xn_.y(), fx_, fy_, sigma_, residuals, J_pose, J_point);
  }

 private:
  Eigen::Vector2d xn_;
  double fx_, fy_, sigma_;
  PoseRotationCache* cache_;  // null: computed per residual (a multi-threaded solve)
};

class StopCallback final : public ceres::IterationCallback {
 public:
  explicit StopCallback(const std::atomic<bool>* stop) : stop_(stop) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary&) override {
    if (stop_->load(std::memory_order_relaxed)) {
      stopped_ = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }
  bool stopped() const { return stopped_; }

 private:
  const std::atomic<bool>* stop_;
  bool stopped_ = false;
};

// Which keyframes move, which are held constant, and which landmarks take part.
struct BaWindow {
  std::vector<KeyframeId> optimised, fixed;
  std::vector<LandmarkId> landmarks;
};

struct Observation {
  LandmarkId lm;
  KeyframeId kf;
  std::size_t point, pose;  // indices into the parameter arrays
  Eigen::Vector2d xn;
  double sigma;
  double initial_e2_px = 0;  // squared pixel error before the optimisation
};

// The reduced camera system of a local window (tens of poses, 6 parameters each) is small and
// dense: DENSE_SCHUR solves it faster than the sparse path; large (global) problems go sparse.
constexpr int kDenseSchurMaxPoses = 40;
// Our solver factors the reduced camera system densely too: up to this many free poses (a local
// window is ~20); beyond, Ceres' sparse Schur (global BA of a grown map).
constexpr int kSchurMaxPoses = 64;

void configure_linear_solver(ceres::Solver::Options& o, int free_poses) {
  static std::once_flag logged;
  const char* name = "DENSE_SCHUR";
  if (free_poses <= kDenseSchurMaxPoses) {
    o.linear_solver_type = ceres::DENSE_SCHUR;
    return;
  }
  if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)) {
    o.linear_solver_type = ceres::SPARSE_SCHUR;
    o.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
    name = "SPARSE_SCHUR (SuiteSparse)";
  } else if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    o.linear_solver_type = ceres::SPARSE_SCHUR;
    o.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
    name = "SPARSE_SCHUR (Eigen sparse)";
  } else {
    o.linear_solver_type = ceres::DENSE_SCHUR;
  }
  std::call_once(logged, [name] { log().info("bundle adjustment: Ceres linear solver {}", name); });
}

std::array<double, 6> to_params(const SE3d& T_c_w) {
  const Eigen::AngleAxisd aa(T_c_w.linear());
  const Eigen::Vector3d w = aa.angle() * aa.axis();
  const Eigen::Vector3d t = T_c_w.translation();
  return {w.x(), w.y(), w.z(), t.x(), t.y(), t.z()};
}

SE3d from_params(const std::array<double, 6>& p) {
  SE3d T = SE3d::Identity();
  T.linear() = so3_exp(Eigen::Vector3d(p[0], p[1], p[2]));
  T.translation() = Eigen::Vector3d(p[3], p[4], p[5]);
  return T;
}

double rms(double sum2, int n) { return n > 0 ? std::sqrt(sum2 / n) : 0.0; }

struct SolveResult {
  bool usable = false, stopped = false;
  std::string message;
};

using PoseIndex = std::map<KeyframeId, std::size_t>;

// Our Levenberg-Marquardt with the points eliminated (schur_solver.hpp): the local BA windows.
SolveResult solve_with_schur(const std::vector<Observation>& obs, const PoseIndex& pose_index,
                             const std::set<KeyframeId>& constant, const std::vector<char>& used,
                             std::vector<std::array<double, 6>>& poses, std::vector<std::array<double, 3>>& points,
                             double fx, double fy, const BundleAdjustmentOptions& options,
                             const std::atomic<bool>* stop) {
  detail::SchurProblem p;
  p.R.resize(poses.size());
  p.t.resize(poses.size());
  p.constant.assign(poses.size(), 1);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    p.R[i] = so3_exp(Eigen::Vector3d(poses[i][0], poses[i][1], poses[i][2]));
    p.t[i] = Eigen::Vector3d(poses[i][3], poses[i][4], poses[i][5]);
  }
  // A pose without observations stays where it is (it is not in Ceres' problem either).
  for (const auto& [id, idx] : pose_index) p.constant[idx] = constant.count(id) || !used[idx] ? 1 : 0;
  p.points.reserve(points.size());
  for (const auto& x : points) p.points.emplace_back(x[0], x[1], x[2]);
  p.observations.reserve(obs.size());
  for (const Observation& o : obs)
    p.observations.push_back(
        {static_cast<std::uint32_t>(o.pose), static_cast<std::uint32_t>(o.point), o.xn, fx / o.sigma, fy / o.sigma});
  p.huber_delta = std::sqrt(options.huber_chi2);
  const detail::SchurSummary s =
      detail::solve_schur(p, std::max(0, options.iterations), stop, options.function_tolerance);
  SolveResult out{s.usable, s.stopped, {}};
  if (!s.usable) {
    out.message = s.message;
    return out;
  }
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (p.constant[i]) continue;
    SE3d T = SE3d::Identity();
    T.linear() = p.R[i];
    T.translation() = p.t[i];
    poses[i] = to_params(T);
  }
  for (std::size_t j = 0; j < points.size(); ++j) points[j] = {p.points[j].x(), p.points[j].y(), p.points[j].z()};
  char brief[160];
  std::snprintf(brief, sizeof brief, "Schur LM, %d iterations (%d accepted), cost %.6g -> %.6g: ", s.iterations,
                s.accepted, s.initial_cost, s.final_cost);
  out.message = brief + s.message;
  return out;
}

// Ceres (sparse Schur for the large problems of global BA).
SolveResult solve_with_ceres(const std::vector<Observation>& obs, const PoseIndex& pose_index,
                             const std::set<KeyframeId>& constant, std::vector<std::array<double, 6>>& poses,
                             std::vector<std::array<double, 3>>& points, double fx, double fy, int free_poses,
                             const BundleAdjustmentOptions& options, const std::atomic<bool>* stop) {
  // One loss shared by every residual; it must outlive the problem.
  const auto huber = std::make_unique<ceres::HuberLoss>(std::sqrt(options.huber_chi2));
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  const bool cached = std::max(1, options.num_threads) == 1;
  std::vector<PoseRotationCache> rotations(cached ? poses.size() : 0);
  for (const Observation& o : obs) {
    problem.AddResidualBlock(new ReprojectionCost(o.xn, fx, fy, o.sigma, cached ? &rotations[o.pose] : nullptr),
                             huber.get(), poses[o.pose].data(), points[o.point].data());
  }
  auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
  for (auto& p : points) ordering->AddElementToGroup(p.data(), 0);
  for (const auto& [id, idx] : pose_index) {
    if (!problem.HasParameterBlock(poses[idx].data())) continue;
    ordering->AddElementToGroup(poses[idx].data(), 1);
    if (constant.count(id)) problem.SetParameterBlockConstant(poses[idx].data());
  }
  ceres::Solver::Options so;
  configure_linear_solver(so, free_poses);
  so.linear_solver_ordering = ordering;
  so.max_num_iterations = std::max(0, options.iterations);
  so.function_tolerance = options.function_tolerance;
  so.num_threads = std::max(1, options.num_threads);
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  std::unique_ptr<StopCallback> callback;
  if (stop) {
    callback = std::make_unique<StopCallback>(stop);
    so.callbacks.push_back(callback.get());
  }
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  SolveResult out;
  out.usable = summary.IsSolutionUsable();
  out.stopped = callback && callback->stopped();
  out.message = out.usable ? summary.BriefReport() : summary.message;
  return out;
}

BundleAdjustmentReport run_bundle_adjustment(Map& map, const BaWindow& win, const PinholeCamera& camera,
                                             const BundleAdjustmentOptions& options, const std::atomic<bool>* stop) {
  BundleAdjustmentReport rep;
  const Map& reading = map;  // const reads do not mark views changed for the next snapshot
  const double fx = camera.intrinsics().fx, fy = camera.intrinsics().fy;
  if (!(options.huber_chi2 > 0) || !std::isfinite(options.huber_chi2)) {
    rep.message = "huber_chi2 = " + std::to_string(options.huber_chi2) + " (must be a positive number)";
    return rep;
  }

  // Parameter storage: poses first the optimised then the fixed keyframes, one block per landmark.
  std::vector<KeyframeId> pose_ids = win.optimised;
  pose_ids.insert(pose_ids.end(), win.fixed.begin(), win.fixed.end());
  std::map<KeyframeId, std::size_t> pose_index;
  std::vector<std::array<double, 6>> poses;
  for (KeyframeId id : pose_ids) {
    const Keyframe* k = reading.keyframe(id);
    if (!k || !k->T_w_c.matrix().allFinite()) continue;
    pose_index[id] = poses.size();
    poses.push_back(to_params(k->T_c_w()));
  }
  const std::set<KeyframeId> fixed_set(win.fixed.begin(), win.fixed.end());
  std::vector<std::array<double, 3>> points;
  std::vector<LandmarkId> point_ids;
  std::vector<Observation> obs;
  std::vector<std::pair<LandmarkId, KeyframeId>> unusable;  // behind the camera before we start
  for (LandmarkId l : win.landmarks) {
    const Landmark* lm = reading.landmark(l);
    if (!lm || !lm->p_w.allFinite()) continue;
    const std::size_t pi = points.size();
    const std::array<double, 3> p{lm->p_w.x(), lm->p_w.y(), lm->p_w.z()};
    std::size_t added = 0;
    for (const auto& [kf_id, kp] : lm->observations) {
      auto it = pose_index.find(kf_id);
      const Keyframe* k = reading.keyframe(kf_id);
      if (it == pose_index.end() || !k || !k->frame) continue;
      const FrameData& f = *k->frame;
      const auto kpi = static_cast<std::size_t>(kp);
      if (kp < 0 || kpi >= f.normalized.size() || kpi >= f.keypoints.size()) continue;
      const auto octave = static_cast<std::size_t>(std::max(0, f.keypoints[kpi].octave));
      const double sigma = octave < f.level_scales.size() ? f.level_scales[octave] : 1.0;
      if (!f.normalized[kpi].allFinite() || !(sigma > 0)) continue;
      double r[2];
      if (!detail::ba_residual(poses[it->second].data(), p.data(), f.normalized[kpi].x(), f.normalized[kpi].y(), fx,
                               fy, sigma, r, nullptr, nullptr)) {
        unusable.emplace_back(l, kf_id);
        continue;
      }
      obs.push_back({l, kf_id, pi, it->second, f.normalized[kpi], sigma, sigma * sigma * (r[0] * r[0] + r[1] * r[1])});
      ++added;
    }
    if (added > 0) {
      points.push_back(p);
      point_ids.push_back(l);
    }
  }
  if (obs.empty()) {
    rep.message = "no usable observations in the window";
    return rep;
  }

  // The gauge: without a constant keyframe seen by the window, the oldest optimised one is held.
  std::vector<char> used(poses.size(), 0);
  for (const Observation& o : obs) used[o.pose] = 1;
  auto in_problem = [&](KeyframeId id) {
    auto it = pose_index.find(id);
    return it != pose_index.end() && used[it->second];
  };
  std::set<KeyframeId> constant;
  for (KeyframeId id : win.fixed)
    if (in_problem(id)) constant.insert(id);
  if (constant.empty()) {
    for (KeyframeId id : win.optimised) {
      if (in_problem(id) && (constant.empty() || id < *constant.begin())) constant = {id};
    }
  }
  for (const auto& [id, idx] : pose_index) {
    if (!in_problem(id)) continue;
    ++(constant.count(id) ? rep.keyframes_fixed : rep.keyframes_optimised);
  }
  rep.landmarks = static_cast<int>(points.size());
  rep.observations = static_cast<int>(obs.size());

  const bool own = options.solver == BaSolver::kSchur && rep.keyframes_optimised <= kSchurMaxPoses;
  const SolveResult solved =
      own ? solve_with_schur(obs, pose_index, constant, used, poses, points, fx, fy, options, stop)
          : solve_with_ceres(obs, pose_index, constant, poses, points, fx, fy, rep.keyframes_optimised, options, stop);
  if (!solved.usable) {
    rep.message = "solver failed: " + solved.message;
    return rep;
  }

  for (const auto& [id, idx] : pose_index) {
    if (constant.count(id) || fixed_set.count(id) || !in_problem(id)) continue;
    const SE3d T_c_w = from_params(poses[idx]);
    if (T_c_w.matrix().allFinite()) map.keyframe(id)->T_w_c = T_c_w.inverse();
  }
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d p(points[i][0], points[i][1], points[i][2]);
    if (p.allFinite()) map.landmark(point_ids[i])->p_w = p;
  }

  // Classify at the final state; RMS before/after over the same (inlier) set.
  std::vector<std::pair<LandmarkId, KeyframeId>> outliers = unusable;
  double sum0 = 0, sum1 = 0;
  int n_in = 0;
  for (const Observation& o : obs) {
    double r[2];
    const bool front = detail::ba_residual(poses[o.pose].data(), points[o.point].data(), o.xn.x(), o.xn.y(), fx, fy,
                                           o.sigma, r, nullptr, nullptr);
    const double chi2 = r[0] * r[0] + r[1] * r[1];
    if (!front || chi2 > options.huber_chi2) {
      outliers.emplace_back(o.lm, o.kf);
      continue;
    }
    sum0 += o.initial_e2_px;
    sum1 += o.sigma * o.sigma * chi2;
    ++n_in;
  }
  rep.initial_rms_px = rms(sum0, n_in);
  rep.final_rms_px = rms(sum1, n_in);

  std::set<KeyframeId> touched_keyframes;
  std::set<LandmarkId> thinned;
  if (options.remove_outliers) {
    for (const auto& [l, k] : outliers) {
      map.erase_observation(l, k);
      touched_keyframes.insert(k);
      thinned.insert(l);
    }
    rep.outliers_removed = static_cast<int>(outliers.size());
    for (LandmarkId l : thinned) {
      const Landmark* lm = reading.landmark(l);
      if (!lm || lm->observations.size() >= 2) continue;
      for (const auto& [k, kp] : lm->observations) touched_keyframes.insert(k);
      map.erase_landmark(l);
    }
  }
  // A landmark that lost an observation needs its descriptor chosen again; one that only moved, its
  // normal and distance range (choosing descriptors again for every landmark of the window was
  // most of what refreshing them cost).
  for (LandmarkId l : point_ids) {
    if (thinned.count(l))
      map.update_landmark_appearance(l);
    else
      map.update_landmark_geometry(l);
  }
  for (KeyframeId k : touched_keyframes) map.update_covisibility(k);

  rep.ok = true;
  rep.message = (solved.stopped ? "interrupted: " : "") + solved.message;
  return rep;
}

}  // namespace

BundleAdjustmentReport local_bundle_adjustment(Map& map, KeyframeId kf, const PinholeCamera& camera,
                                               const BundleAdjustmentOptions& options,
                                               const std::atomic<bool>* stop) {
  BundleAdjustmentReport rep;
  const Map& reading = map;  // const reads do not mark views changed for the next snapshot
  if (stop && stop->load()) {
    rep.ok = true;
    rep.message = "interrupted before it started";
    return rep;
  }
  if (!reading.keyframe(kf)) {
    rep.message = "local BA: keyframe " + std::to_string(kf) + " is not in the map";
    return rep;
  }
  BaWindow win;
  const auto window = static_cast<std::size_t>(std::max(0, options.window_keyframes));
  win.optimised = map.covisible(kf, window, std::max(1, options.window_min_weight));
  if (win.optimised.empty()) win.optimised = map.covisible(kf, window);
  win.optimised.push_back(kf);
  std::sort(win.optimised.begin(), win.optimised.end());
  std::set<LandmarkId> lms;
  for (KeyframeId k : win.optimised) {
    for (LandmarkId l : reading.keyframe(k)->landmarks)
      if (l != kNoId && reading.landmark(l)) lms.insert(l);
  }
  if (lms.empty()) {
    rep.message = "local BA: keyframe " + std::to_string(kf) + " and its covisible keyframes see no landmarks";
    return rep;
  }
  win.landmarks.assign(lms.begin(), lms.end());
  const std::set<KeyframeId> local(win.optimised.begin(), win.optimised.end());
  std::set<KeyframeId> fixed;
  for (LandmarkId l : win.landmarks) {
    for (const auto& [k, kp] : reading.landmark(l)->observations)
      if (!local.count(k) && reading.keyframe(k)) fixed.insert(k);
  }
  win.fixed.assign(fixed.begin(), fixed.end());
  rep = run_bundle_adjustment(map, win, camera, options, stop);
  if (!rep.ok) rep.message = "local BA around keyframe " + std::to_string(kf) + ": " + rep.message;
  return rep;
}

BundleAdjustmentReport global_bundle_adjustment(Map& map, const PinholeCamera& camera,
                                                const BundleAdjustmentOptions& options,
                                                const std::atomic<bool>* stop) {
  BundleAdjustmentReport rep;
  if (map.keyframe_count() == 0 || map.landmark_count() == 0) {
    rep.message = "global BA: the map has no keyframes or no landmarks";
    return rep;
  }
  BaWindow win;
  for (const auto& [id, k] : map.keyframes()) (win.fixed.empty() ? win.fixed : win.optimised).push_back(id);
  for (const auto& [id, lm] : map.landmarks()) win.landmarks.push_back(id);
  std::sort(win.landmarks.begin(), win.landmarks.end());
  rep = run_bundle_adjustment(map, win, camera, options, stop);
  if (!rep.ok) rep.message = "global BA: " + rep.message;
  return rep;
}

}  // namespace qdslam
