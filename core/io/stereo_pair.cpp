// Loading a calibrated stereo pair in the Hamlyn layout.
#include "core/io/stereo_pair.hpp"

#include <Eigen/SVD>
#include <cmath>
#include <filesystem>
#include <vector>

#include "core/base/error.hpp"
#include "core/io/calibration.hpp"
#include "core/io/dataset_sources.hpp"
#include "core/io/io_util.hpp"

namespace qdslam {

namespace fs = std::filesystem;

SE3d read_rigid_4x4(const std::string& path) {
  std::string text = io_detail::read_file(path);
  for (char& c : text)
    if (c == '\n' || c == ',') c = ' ';
  std::vector<double> v;
  for (const auto tok : io_detail::split_ws(text)) {
    double x = 0;
    if (!io_detail::parse_double(tok, x) || !std::isfinite(x))
      throw IoError(path + ": '" + std::string(tok) + "' is not a finite number");
    v.push_back(x);
  }
  if (v.size() != 16) throw IoError(path + ": expected 16 numbers (a 4x4 matrix), found " + std::to_string(v.size()));
  if (std::abs(v[12]) > 1e-9 || std::abs(v[13]) > 1e-9 || std::abs(v[14]) > 1e-9 || std::abs(v[15] - 1.0) > 1e-9)
    throw IoError(path + ": the last row must be 0 0 0 1");
  Eigen::Matrix3d R;
  R << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d U = svd.matrixU();
  if ((U * svd.matrixV().transpose()).determinant() < 0) U.col(2) *= -1.0;
  const Eigen::Matrix3d R_orth = U * svd.matrixV().transpose();
  if ((R_orth - R).norm() > 1e-2) throw IoError(path + ": the 3x3 part is not a rotation");
  SE3d T = SE3d::Identity();
  T.linear() = R_orth;
  T.translation() = Eigen::Vector3d(v[3], v[7], v[11]);
  return T;
}

namespace {

fs::path find_one(const fs::path& dir, const std::vector<std::string>& needles, const char* what) {
  std::vector<fs::path> hits;
  for (const auto& p : io_detail::list_files(dir, {".png"})) {
    const std::string name = io_detail::to_lower(p.filename().string());
    if (name.find("mask") != std::string::npos) continue;
    for (const auto& n : needles)
      if (name.find(n) != std::string::npos) {
        hits.push_back(p);
        break;
      }
  }
  if (hits.size() != 1)
    throw IoError(dir.string() + ": expected exactly one " + what + " image (PNG named *_L_* or *left*), found " +
                  std::to_string(hits.size()));
  return hits.front();
}

}  // namespace

StereoPair load_hamlyn_pair(const std::string& dir_in) {
  fs::path dir(dir_in);
  if (!io_detail::is_file(dir / "calib.l2r.4x4") && io_detail::is_file(dir / "src" / "calib.l2r.4x4")) dir /= "src";
  if (!io_detail::is_dir(dir)) throw IoError(dir_in + ": not a directory");
  StereoPair pair;
  pair.left_path = find_one(dir, {"_l_", "_l.", "left"}, "left").string();
  pair.right_path = find_one(dir, {"_r_", "_r.", "right"}, "right").string();
  pair.left = io_detail::read_frame_image(pair.left_path);
  pair.right = io_detail::read_frame_image(pair.right_path);
  if (pair.left.size() != pair.right.size() || pair.left.type() != pair.right.type())
    throw IoError(pair.right_path + ": size or type differs from the left image " + pair.left_path);
  const int w = pair.left.cols, h = pair.left.rows;
  auto need = [&](const char* name) {
    const fs::path p = dir / name;
    if (!io_detail::is_file(p)) throw IoError(p.string() + ": missing calibration file");
    return p.string();
  };
  pair.left_intrinsics =
      read_hamlyn_calibration(need("calib.left.intrinsic.txt"), need("calib.left.distortion.txt"), w, h);
  pair.right_intrinsics =
      read_hamlyn_calibration(need("calib.right.intrinsic.txt"), need("calib.right.distortion.txt"), w, h);
  pair.T_r_l = read_rigid_4x4(need("calib.l2r.4x4"));
  for (const auto& p : io_detail::list_files(dir, {".png"}))
    if (io_detail::to_lower(p.filename().string()).find("mask") != std::string::npos) {
      pair.mask = io_detail::read_mask(p.string(), pair.left.size());
      break;
    }
  return pair;
}

}  // namespace qdslam
