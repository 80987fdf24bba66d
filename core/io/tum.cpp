// TUM RGB-D trajectory files and KITTI odometry pose files.
#include <Eigen/SVD>
#include <cmath>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <iterator>

#include "core/base/error.hpp"
#include "core/io/io_util.hpp"
#include "core/io/tum.hpp"

namespace qdslam {

namespace {

[[noreturn]] void fail_line(const std::string& path, std::size_t line, const std::string& what) {
  throw IoError(path + ": line " + std::to_string(line) + ": " + what);
}

bool is_comment(const std::vector<std::string_view>& tok) { return tok.empty() || tok[0].front() == '#'; }

void parse_numbers(const std::string& path, std::size_t line, const std::vector<std::string_view>& tok, double* out) {
  for (std::size_t i = 0; i < tok.size(); ++i) {
    if (!io_detail::parse_double(tok[i], out[i]))
      fail_line(path, line, "field " + std::to_string(i + 1) + " '" + std::string(tok[i]) + "' is not a number");
    if (!std::isfinite(out[i])) fail_line(path, line, "field " + std::to_string(i + 1) + " is not finite");
  }
}

// Calls row(line_number, values) for every non-comment line, which must hold exactly N numbers.
template <std::size_t N, class F>
void for_each_row(const std::string& path, const char* layout, F&& row) {
  const std::string text = io_detail::read_file(path);
  io_detail::LineReader lines(text);
  std::string_view line;
  std::vector<std::string_view> tok;
  while (lines.next(line)) {
    io_detail::split_ws(line, tok);
    if (is_comment(tok)) continue;
    const std::size_t ln = lines.line_number();
    if (tok.size() != N)
      fail_line(path, ln, "expected " + std::to_string(N) + " " + layout + ", found " + std::to_string(tok.size()));
    double v[N];
    parse_numbers(path, ln, tok, v);
    row(ln, v);
  }
}

}  // namespace

Trajectory read_tum(const std::string& path) {
  Trajectory out;
  for_each_row<8>(path, "fields 'timestamp tx ty tz qx qy qz qw'", [&](std::size_t ln, const double* v) {
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    const double norm = q.norm();
    if (norm < 1e-12) fail_line(path, ln, "the quaternion has zero norm");
    q.coeffs() /= norm;
    StampedPose p;
    p.timestamp = v[0];
    p.T_w_c.linear() = q.toRotationMatrix();
    p.T_w_c.translation() = Eigen::Vector3d(v[1], v[2], v[3]);
    out.push_back(p);
  });
  return out;
}

void write_tum(const std::string& path, const Trajectory& trajectory) {
  std::string text = "# timestamp tx ty tz qx qy qz qw\n";
  text.reserve(text.size() + trajectory.size() * 110);
  for (std::size_t i = 0; i < trajectory.size(); ++i) {
    const auto& p = trajectory[i];
    const Eigen::Vector3d t = p.T_w_c.translation();
    const Eigen::Quaterniond q(p.T_w_c.rotation());
    if (!std::isfinite(p.timestamp) || !t.allFinite() || !q.coeffs().allFinite())
      throw IoError(path + ": cannot write pose " + std::to_string(i) + ": it is not finite");
    fmt::format_to(std::back_inserter(text), "{:.6f} {} {} {} {} {} {} {}\n", p.timestamp,
                   t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  }
  io_detail::write_file(path, {text});
}

Trajectory read_kitti_poses(const std::string& path, const std::vector<double>& times) {
  Trajectory out;
  for_each_row<12>(path, "numbers (row-major 3x4 [R|t])", [&](std::size_t ln, const double* v) {
    Eigen::Matrix3d R;
    R << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    // The files carry 6-7 digits; project onto the nearest rotation so downstream code can
    // rely on R^T R = I.
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d U = svd.matrixU();
    if ((U * svd.matrixV().transpose()).determinant() < 0) U.col(2) *= -1.0;
    const Eigen::Matrix3d R_orth = U * svd.matrixV().transpose();
    if ((R_orth - R).norm() > 1e-2)
      fail_line(path, ln, fmt::format("the 3x3 part is not a rotation (distance to the nearest rotation {:.3g})",
                                      (R_orth - R).norm()));
    StampedPose p;
    p.T_w_c.linear() = R_orth;
    p.T_w_c.translation() = Eigen::Vector3d(v[3], v[7], v[11]);
    p.timestamp = static_cast<double>(out.size()) / 10.0;
    out.push_back(p);
  });
  if (!times.empty()) {
    if (times.size() != out.size())
      throw IoError(path + ": " + std::to_string(out.size()) + " poses but " + std::to_string(times.size()) +
                    " timestamps were given");
    for (std::size_t i = 0; i < out.size(); ++i) out[i].timestamp = times[i];
  }
  return out;
}

}  // namespace qdslam
