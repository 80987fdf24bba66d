// Correspondence and matrix text files (see eval_input.hpp).
#include "core/eval/eval_input.hpp"

#include <Eigen/SVD>
#include <cmath>
#include <fstream>
#include <sstream>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

std::ifstream open_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw IoError(path + ": cannot open for reading");
  return in;
}

// Splits a line (comment stripped) into numbers; false when a token is not a finite number.
bool parse_numbers(std::string line, std::vector<double>& out) {
  if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
  std::istringstream is(line);
  std::string token;
  while (is >> token) {
    std::size_t used = 0;
    double v = 0.0;
    try {
      v = std::stod(token, &used);
    } catch (const std::exception&) {
      return false;
    }
    if (used != token.size() || !std::isfinite(v)) return false;
    out.push_back(v);
  }
  return true;
}

}  // namespace

Correspondences read_correspondences(const std::string& path) {
  std::ifstream in = open_text(path);
  Correspondences c;
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no) {
    std::vector<double> v;
    if (!parse_numbers(line, v))
      throw IoError(path + ":" + std::to_string(line_no) + ": not a number (expected 'x y z X Y Z')");
    if (v.empty()) continue;
    if (v.size() != 6)
      throw IoError(path + ":" + std::to_string(line_no) + ": " + std::to_string(v.size()) +
                    " numbers, expected 6 ('x y z X Y Z': cloud point then mesh point)");
    c.src.emplace_back(v[0], v[1], v[2]);
    c.dst.emplace_back(v[3], v[4], v[5]);
  }
  if (in.bad()) throw IoError(path + ": read error");
  if (c.src.size() < 3)
    throw IoError(path + ": " + std::to_string(c.src.size()) + " correspondences, at least 3 are needed");
  return c;
}

Sim3 sim3_from_matrix(const Eigen::Matrix4d& m) {
  if (!m.allFinite()) throw InputError("transform matrix has non-finite entries");
  if (m.block<1, 3>(3, 0).cwiseAbs().maxCoeff() > 1e-9 || std::abs(m(3, 3) - 1.0) > 1e-9)
    throw InputError("transform matrix: bottom row must be 0 0 0 1");
  const Eigen::Matrix3d A = m.topLeftCorner<3, 3>();
  const double det = A.determinant();
  if (!(det > 0.0)) throw InputError("transform matrix: the 3x3 part has determinant <= 0 (a reflection or singular)");
  const double s = std::cbrt(det);
  const Eigen::Matrix3d R = A / s;
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6)
    throw InputError("transform matrix: the 3x3 part is not a uniform scale times a rotation");
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Sim3 T;
  T.s = s;
  T.R = svd.matrixU() * svd.matrixV().transpose();
  T.t = m.topRightCorner<3, 1>();
  return T;
}

Sim3 read_sim3_matrix(const std::string& path) {
  std::ifstream in = open_text(path);
  std::vector<double> v;
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no)
    if (!parse_numbers(line, v)) throw IoError(path + ":" + std::to_string(line_no) + ": not a number");
  if (in.bad()) throw IoError(path + ": read error");
  if (v.size() != 16)
    throw IoError(path + ": " + std::to_string(v.size()) + " numbers, expected 16 (a 4x4 matrix, row-major)");
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[static_cast<std::size_t>(4 * r + c)];
  try {
    return sim3_from_matrix(m);
  } catch (const InputError& e) {
    throw IoError(path + ": " + e.what());
  }
}

}  // namespace qdslam
