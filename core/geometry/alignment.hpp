// Closed-form alignment of corresponding 3D point sets, dst ≈ s·R·src + t (least squares):
// Umeyama (1991, SVD of the cross-covariance) and Horn (1987, unit quaternions). Both minimise
// the same objective, Σ|dst_i − (s·R·src_i + t)|², so they agree to rounding on any input; the
// evaluators use Umeyama, Horn is there for the landmark initialisation the paper describes and
// as an independent check. Loop closing (core/loop) estimates its Sim3 hypotheses with Umeyama.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/geometry/pose.hpp"

namespace qdslam {

// Sim3 (with_scale) or SE3 (s fixed to 1). Throws InputError for fewer than 3 pairs, size
// mismatch, non-finite coordinates, or degenerate sets (all points identical or collinear) whose
// rotation is not determined.
Sim3 umeyama_alignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                       bool with_scale = true);

// Horn's quaternion method; scale as in Horn 1987 §2.D for the non-symmetric problem
// (s = Σ dst'·R·src' / Σ|src'|², primes = centred), which is the least-squares optimum above.
// Same preconditions and errors as umeyama_alignment.
Sim3 horn_alignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                    bool with_scale = true);

}  // namespace qdslam
