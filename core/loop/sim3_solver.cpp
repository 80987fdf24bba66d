// Sim3 RANSAC (see sim3_solver.hpp).
#include "core/loop/sim3_solver.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

#include "core/base/error.hpp"
#include "core/geometry/alignment.hpp"

namespace qdslam {
namespace {

bool reprojects(const Eigen::Vector3d& p_c, const Eigen::Vector2d& xn, double fx, double fy, double bound) {
  if (!(p_c.z() > 0.0)) return false;
  const double ex = (p_c.x() / p_c.z() - xn.x()) * fx;
  const double ey = (p_c.y() / p_c.z() - xn.y()) * fy;
  return ex * ex + ey * ey <= bound;
}

std::vector<int> inliers_of(const Sim3& S12, const std::vector<Sim3Pair>& pairs, const Sim3Options& o) {
  std::vector<int> in;
  for (std::size_t i = 0; i < pairs.size(); ++i)
    if (sim3_inlier(S12, pairs[i], o.fx, o.fy, o.chi2)) in.push_back(static_cast<int>(i));
  return in;
}

// Least-squares fit on a subset; nullopt when the subset is degenerate.
std::optional<Sim3> fit(const std::vector<Sim3Pair>& pairs, const std::vector<int>& subset) {
  std::vector<Eigen::Vector3d> src, dst;
  src.reserve(subset.size());
  dst.reserve(subset.size());
  for (int i : subset) {
    src.push_back(pairs[static_cast<std::size_t>(i)].p2);
    dst.push_back(pairs[static_cast<std::size_t>(i)].p1);
  }
  try {
    Sim3 S = umeyama_alignment(src, dst, true);
    if (!std::isfinite(S.s) || S.s <= 0.0) return std::nullopt;
    return S;
  } catch (const InputError&) {
    return std::nullopt;  // collinear or coincident sample
  }
}

}  // namespace

bool sim3_inlier(const Sim3& S12, const Sim3Pair& pair, double fx, double fy, double chi2) {
  return reprojects(S12 * pair.p2, pair.xn1, fx, fy, chi2 * pair.sigma2_1) &&
         reprojects(S12.inverse() * pair.p1, pair.xn2, fx, fy, chi2 * pair.sigma2_2);
}

Sim3Result estimate_sim3(const std::vector<Sim3Pair>& pairs, const Sim3Options& o) {
  Sim3Result best;
  if (pairs.size() < 3 || static_cast<int>(pairs.size()) < o.min_inliers) return best;
  std::mt19937 rng(o.seed);
  std::uniform_int_distribution<std::size_t> pick(0, pairs.size() - 1);
  for (int it = 0; it < o.iterations; ++it) {
    std::vector<int> sample;
    while (sample.size() < 3) {
      const int i = static_cast<int>(pick(rng));
      if (std::find(sample.begin(), sample.end(), i) == sample.end()) sample.push_back(i);
    }
    const auto S = fit(pairs, sample);
    if (!S) continue;
    std::vector<int> in = inliers_of(*S, pairs, o);
    if (in.size() > best.inliers.size()) {
      best.S12 = *S;
      best.inliers = std::move(in);
    }
  }
  if (static_cast<int>(best.inliers.size()) < o.min_inliers) return {};
  // Refit on the inliers twice: the minimal sample's noise is averaged out, and the set it
  // then explains is taken as final.
  for (int round = 0; round < 2; ++round) {
    const auto S = fit(pairs, best.inliers);
    if (!S) break;
    std::vector<int> in = inliers_of(*S, pairs, o);
    if (static_cast<int>(in.size()) < o.min_inliers) break;
    best.S12 = *S;
    best.inliers = std::move(in);
  }
  best.ok = static_cast<int>(best.inliers.size()) >= o.min_inliers;
  return best;
}

}  // namespace qdslam
