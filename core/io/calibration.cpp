// Camera calibration files: OpenCV FileStorage calibrations, ROS camera_info, ORB-SLAM /
// stella_vslam settings (format detected from the content), their writers, and the plain-text
// layouts of the real data sets (KITTI, Hamlyn, fx fy cx cy).
#include "core/io/calibration.hpp"

#include <yaml-cpp/yaml.h>

#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <map>
#include <opencv2/core.hpp>
#include <optional>
#include <string_view>
#include <vector>

#include "core/base/error.hpp"
#include "core/io/io_util.hpp"

namespace qdslam {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& msg) { throw IoError(path + ": " + msg); }

// OpenCV's messages end in a newline.
std::string cv_message(const cv::Exception& e) {
  std::string m = e.msg;
  while (!m.empty() && std::isspace(static_cast<unsigned char>(m.back()))) m.pop_back();
  return m;
}

// Shortest text that reads back as the same double.
std::string show(double v) {
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, res.ptr);
}

// Every reader ends here, so that an IoError (naming the file) and not an InputError reports a
// value the camera model rejects.
CameraIntrinsics checked(const CameraIntrinsics& k, const std::string& path) {
  try {
    const PinholeCamera cam(k);
  } catch (const InputError& e) {
    fail(path, std::string("invalid calibration: ") + e.what());
  }
  return k;
}

// Row-major 3x3 K; we model neither skew nor a non-unit K(2,2).
void set_camera_matrix(CameraIntrinsics& k, const std::vector<double>& m, const std::string& path,
                       const std::string& key) {
  const double tol = 1e-9;
  for (int i : {1, 3, 6, 7}) {
    if (std::abs(m[static_cast<size_t>(i)]) > tol * std::max(1.0, std::abs(m[0]))) {
      fail(path, "'" + key + "' is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1]: element (" + std::to_string(i / 3) +
                     "," + std::to_string(i % 3) + ") = " + show(m[static_cast<size_t>(i)]) +
                     (i == 1 ? " (skew is not modelled)" : ""));
    }
  }
  if (std::abs(m[8] - 1.0) > tol) {
    fail(path, "'" + key + "' is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1]: element (2,2) = " + show(m[8]));
  }
  k.fx = m[0];
  k.cx = m[2];
  k.fy = m[4];
  k.cy = m[5];
}

// OpenCV's coefficient order: k1 k2 p1 p2 k3 | k4 k5 k6 | s1 s2 s3 s4 | tauX tauY.
std::array<double, 5> plumb_bob(const std::vector<double>& d, const std::string& path, const std::string& key) {
  static constexpr const char* kNames[14] = {"k1", "k2", "p1", "p2", "k3", "k4",   "k5",
                                             "k6", "s1", "s2", "s3", "s4", "tauX", "tauY"};
  const size_t n = d.size();
  if (n != 0 && n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
    fail(path, "'" + key + "' has " + std::to_string(n) + " coefficients (expected 4, 5, 8, 12 or 14)");
  }
  for (size_t i = 5; i < n; ++i) {
    if (d[i] != 0.0) {
      fail(path, "'" + key + "': coefficient " + kNames[i] + " = " + show(d[i]) +
                     " is not zero; qdslam models only k1 k2 p1 p2 k3 (rational, thin-prism and tilt terms "
                     "are not supported)");
    }
  }
  std::array<double, 5> out{0, 0, 0, 0, 0};
  for (size_t i = 0; i < std::min<size_t>(n, 5); ++i) out[i] = d[i];
  return out;
}

int to_int(double v, const std::string& path, const std::string& key) {
  if (!(std::floor(v) == v) || std::abs(v) > 1e9) fail(path, "'" + key + "' = " + show(v) + " is not an integer");
  return static_cast<int>(v);
}

// ---------------------------------------------------------------- flat key/value settings
// ORB-SLAM settings are cv::FileStorage files with keys such as "Camera.fx"; stella_vslam's are
// plain YAML, flat ("Camera.fx") or nested ("Camera: {fx: ...}"). Both become one flat map.
struct Setting {
  std::string text;
  std::optional<double> number;
};
using FlatSettings = std::map<std::string, Setting>;

void flatten(const cv::FileNode& node, const std::string& prefix, FlatSettings& out) {
  for (auto it = node.begin(); it != node.end(); ++it) {
    const cv::FileNode n = *it;
    const std::string key = prefix + n.name();
    if (n.isMap()) {
      flatten(n, key + ".", out);
    } else if (n.isInt()) {
      out[key] = {std::to_string(static_cast<int>(n)), static_cast<double>(static_cast<int>(n))};
    } else if (n.isReal()) {
      out[key] = {show(static_cast<double>(n)), static_cast<double>(n)};
    } else if (n.isString()) {
      out[key] = {static_cast<std::string>(n), std::nullopt};
    }
  }
}

void flatten(const YAML::Node& node, const std::string& prefix, FlatSettings& out) {
  for (const auto& kv : node) {
    if (!kv.first.IsScalar()) continue;
    const std::string key = prefix + kv.first.Scalar();
    if (kv.second.IsMap()) {
      flatten(kv.second, key + ".", out);
    } else if (kv.second.IsScalar()) {
      Setting s{kv.second.Scalar(), std::nullopt};
      double v = 0;
      if (io_detail::parse_double(s.text, v)) s.number = v;
      out[key] = s;
    }
  }
}

bool is_orb_settings(const FlatSettings& s) { return s.count("Camera.fx") || s.count("Camera1.fx"); }

const Setting* find_first(const FlatSettings& s, std::initializer_list<std::string> keys) {
  for (const auto& k : keys) {
    if (auto it = s.find(k); it != s.end()) return &it->second;
  }
  return nullptr;
}

double orb_number(const FlatSettings& s, const std::string& key, const std::string& path,
                  std::optional<double> fallback = std::nullopt) {
  const auto it = s.find(key);
  if (it == s.end()) {
    if (fallback) return *fallback;
    fail(path, "missing key '" + key + "'");
  }
  if (!it->second.number) fail(path, "'" + key + "': value '" + it->second.text + "' is not a number");
  return *it->second.number;
}

int orb_size(const FlatSettings& s, std::initializer_list<std::string> keys, const std::string& path) {
  for (const auto& k : keys) {
    if (s.count(k)) return to_int(orb_number(s, k, path), path, k);
  }
  std::string tried;
  for (const auto& k : keys) tried += (tried.empty() ? "'" : ", '") + k + "'";
  fail(path, "missing image size key (tried " + tried + ")");
}

CameraIntrinsics read_orb_settings(const FlatSettings& s, const std::string& path) {
  const std::string p = s.count("Camera1.fx") ? "Camera1." : "Camera.";
  // ORB-SLAM3 names the model in Camera.type, stella_vslam in Camera.model.
  if (const Setting* type = find_first(s, {"Camera.type", "Camera1.type"})) {
    if (io_detail::to_lower(type->text) != "pinhole") {
      fail(path, "'Camera.type' = '" + type->text + "' is not supported (only PinHole)");
    }
  }
  if (const Setting* model = find_first(s, {"Camera.model", "Camera1.model"})) {
    if (io_detail::to_lower(model->text) != "perspective") {
      fail(path, "'Camera.model' = '" + model->text + "' is not supported (only perspective)");
    }
  }
  CameraIntrinsics k;
  k.fx = orb_number(s, p + "fx", path);
  k.fy = orb_number(s, p + "fy", path);
  k.cx = orb_number(s, p + "cx", path);
  k.cy = orb_number(s, p + "cy", path);
  k.dist = {orb_number(s, p + "k1", path), orb_number(s, p + "k2", path), orb_number(s, p + "p1", path),
            orb_number(s, p + "p2", path), orb_number(s, p + "k3", path, 0.0)};
  k.width = orb_size(s, {p + "width", "Camera.width", "Camera.cols"}, path);
  k.height = orb_size(s, {p + "height", "Camera.height", "Camera.rows"}, path);
  return checked(k, path);
}

// ---------------------------------------------------------------- OpenCV FileStorage
double fs_number(const cv::FileNode& n, const std::string& path, const std::string& key) {
  if (n.isInt()) return static_cast<int>(n);
  if (n.isReal()) return static_cast<double>(n);
  if (n.isString()) fail(path, "'" + key + "': value '" + static_cast<std::string>(n) + "' is not a number");
  fail(path, "'" + key + "' is not a number");
}

int fs_int(const cv::FileNode& parent, const std::string& key, const std::string& path) {
  const cv::FileNode n = parent[key];
  if (n.empty() || n.isNone()) fail(path, "missing key '" + key + "'");
  return to_int(fs_number(n, path, key), path, key);
}

// An !!opencv-matrix node; the elements are read one by one so that a bad one can be named.
std::vector<double> fs_matrix(const cv::FileNode& parent, const std::string& key, const std::string& path, int& rows,
                              int& cols) {
  const cv::FileNode n = parent[key];
  if (n.empty() || n.isNone()) fail(path, "missing key '" + key + "'");
  if (!n.isMap()) fail(path, "'" + key + "' is not an !!opencv-matrix (rows, cols, dt, data)");
  rows = fs_int(n, "rows", path + ": '" + key + "'");
  cols = fs_int(n, "cols", path + ": '" + key + "'");
  const cv::FileNode data = n["data"];
  if (data.empty() || !data.isSeq()) fail(path, "'" + key + "' has no 'data' list");
  std::vector<double> v;
  for (auto it = data.begin(); it != data.end(); ++it) {
    v.push_back(fs_number(*it, path, key + ".data[" + std::to_string(v.size()) + "]"));
  }
  if (rows < 0 || cols < 0 || v.size() != static_cast<size_t>(rows) * static_cast<size_t>(cols)) {
    fail(path, "'" + key + "' declares " + std::to_string(rows) + "x" + std::to_string(cols) + " but holds " +
                   std::to_string(v.size()) + " values");
  }
  return v;
}

CameraIntrinsics read_opencv_calibration(const cv::FileStorage& fs, const std::string& path) {
  const cv::FileNode root = fs.root();
  CameraIntrinsics k;
  k.width = fs_int(root, "image_width", path);
  k.height = fs_int(root, "image_height", path);
  int rows = 0, cols = 0;
  const std::vector<double> m = fs_matrix(root, "camera_matrix", path, rows, cols);
  if (rows != 3 || cols != 3) {
    fail(path, "'camera_matrix' is " + std::to_string(rows) + "x" + std::to_string(cols) + ", expected 3x3");
  }
  set_camera_matrix(k, m, path, "camera_matrix");
  const std::vector<double> d = fs_matrix(root, "distortion_coefficients", path, rows, cols);
  if (rows != 1 && cols != 1 && !d.empty()) {
    fail(path, "'distortion_coefficients' is " + std::to_string(rows) + "x" + std::to_string(cols) +
                   ", expected a row or column vector");
  }
  k.dist = plumb_bob(d, path, "distortion_coefficients");
  return checked(k, path);
}

CameraIntrinsics read_file_storage(std::string text, const std::string& path) {
  // cv::FileStorage recognises YAML only by its "%YAML" header.
  if (text.rfind("%YAML", 0) != 0 && text.rfind("<?xml", 0) != 0) text = "%YAML:1.0\n" + text;
  cv::FileStorage fs;
  try {
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  } catch (const cv::Exception& e) {
    fail(path, "not a valid OpenCV FileStorage file: " + cv_message(e));
  }
  if (!fs.isOpened()) fail(path, "not a valid OpenCV FileStorage file");
  try {
    if (!fs["camera_matrix"].empty()) return read_opencv_calibration(fs, path);
    FlatSettings flat;
    flatten(fs.root(), "", flat);
    if (is_orb_settings(flat)) return read_orb_settings(flat, path);
  } catch (const cv::Exception& e) {
    fail(path, "malformed OpenCV FileStorage content: " + cv_message(e));
  }
  fail(path,
       "OpenCV FileStorage file with neither 'camera_matrix' (OpenCV calibration) nor 'Camera.fx' / "
       "'Camera1.fx' (ORB-SLAM settings)");
}

// ---------------------------------------------------------------- ROS camera_info (yaml-cpp)
YAML::Node yaml_required(const YAML::Node& parent, const std::string& key, const std::string& path) {
  const YAML::Node n = parent[key];
  if (!n || n.IsNull()) fail(path, "missing key '" + key + "'");
  return n;
}

double yaml_number(const YAML::Node& n, const std::string& key, const std::string& path) {
  double v = 0;
  if (!n.IsScalar() || !io_detail::parse_double(n.Scalar(), v)) {
    fail(path,
         "'" + key + "': value '" + (n.IsScalar() ? n.Scalar() : std::string("<not a scalar>")) + "' is not a number");
  }
  return v;
}

int yaml_int(const YAML::Node& parent, const std::string& key, const std::string& path) {
  return to_int(yaml_number(yaml_required(parent, key, path), key, path), path, key);
}

// ROS matrix {rows, cols, data}; expected_rows / expected_cols < 0 means any.
std::vector<double> yaml_matrix(const YAML::Node& parent, const std::string& key, const std::string& path,
                                int expected_rows, int expected_cols) {
  const YAML::Node n = yaml_required(parent, key, path);
  if (!n.IsMap()) fail(path, "'" + key + "' must be a mapping {rows, cols, data}");
  const int rows = yaml_int(n, "rows", path + ": '" + key + "'");
  const int cols = yaml_int(n, "cols", path + ": '" + key + "'");
  const YAML::Node data = yaml_required(n, "data", path + ": '" + key + "'");
  if (!data.IsSequence()) fail(path, "'" + key + ".data' must be a list of numbers");
  std::vector<double> v;
  for (const auto& e : data) v.push_back(yaml_number(e, key + ".data[" + std::to_string(v.size()) + "]", path));
  const std::string shape = std::to_string(rows) + "x" + std::to_string(cols);
  if ((expected_rows >= 0 && rows != expected_rows) || (expected_cols >= 0 && cols != expected_cols)) {
    fail(path, "'" + key + "' is " + shape + ", expected " +
                   (expected_rows >= 0 ? std::to_string(expected_rows) : std::string("N")) + "x" +
                   (expected_cols >= 0 ? std::to_string(expected_cols) : std::string("N")));
  }
  if (rows < 0 || cols < 0 || v.size() != static_cast<size_t>(rows) * static_cast<size_t>(cols)) {
    fail(path, "'" + key + "' declares " + shape + " but holds " + std::to_string(v.size()) + " values");
  }
  return v;
}

CameraIntrinsics read_ros_camera_info(const YAML::Node& root, const std::string& path) {
  CameraIntrinsics k;
  k.width = yaml_int(root, "image_width", path);
  k.height = yaml_int(root, "image_height", path);
  set_camera_matrix(k, yaml_matrix(root, "camera_matrix", path, 3, 3), path, "camera_matrix");
  std::string model = "plumb_bob";
  if (const YAML::Node m = root["distortion_model"]; m && !m.IsNull()) {
    if (!m.IsScalar()) fail(path, "'distortion_model' must be a string");
    model = m.Scalar();
  }
  const std::vector<double> d = yaml_matrix(root, "distortion_coefficients", path, 1, -1);
  if (model == "plumb_bob") {
    if (d.size() > 5) {
      fail(path, "'distortion_coefficients' has " + std::to_string(d.size()) +
                     " coefficients, plumb_bob has at most 5 (k1 k2 p1 p2 k3)");
    }
  } else if (model == "rational_polynomial") {
    if (d.size() != 8) {
      fail(path,
           "'distortion_coefficients' has " + std::to_string(d.size()) + " coefficients, rational_polynomial has 8");
    }
  } else {
    fail(path, "'distortion_model' = '" + model +
                   "' is not supported (plumb_bob, or rational_polynomial with k4 = k5 = k6 = 0)");
  }
  k.dist = plumb_bob(d, path, "distortion_coefficients");
  // Optional in a hand-written file, but when present they must have the camera_info shapes.
  if (root["rectification_matrix"]) yaml_matrix(root, "rectification_matrix", path, 3, 3);
  if (root["projection_matrix"]) yaml_matrix(root, "projection_matrix", path, 3, 4);
  return checked(k, path);
}

const char* const kTriedFormats =
    "tried OpenCV calibration YAML/XML (camera_matrix: !!opencv-matrix, image_width, image_height), ROS "
    "camera_info YAML (camera_matrix: {rows, cols, data}), ORB-SLAM2/3 and stella_vslam settings (Camera.fx or "
    "Camera1.fx); KITTI calib.txt, Hamlyn intrinsic/distortion text and fx fy cx cy lists carry no image size: "
    "read them with read_kitti_calibration, read_hamlyn_calibration or read_fxfycxcy";

// ---------------------------------------------------------------- plain-text layouts
std::vector<double> parse_numbers(std::string_view text, const std::string& path, bool first_line_only = false) {
  std::vector<double> out;
  io_detail::LineReader lines(text);
  std::string_view line;
  bool label_allowed = true;
  while (lines.next(line)) {
    const auto tokens = io_detail::split_ws(line);
    if (tokens.empty()) continue;
    for (const std::string_view tok : tokens) {
      // KITTI labels its matrices ("P0:"); only a leading label is allowed.
      if (label_allowed && first_line_only && tok.back() == ':') {
        label_allowed = false;
        continue;
      }
      label_allowed = false;
      double v = 0;
      if (!io_detail::parse_double(tok, v)) {
        fail(path, "line " + std::to_string(lines.line_number()) + ": '" + std::string(tok) + "' is not a number");
      }
      out.push_back(v);
    }
    if (first_line_only) break;
  }
  return out;
}

}  // namespace

CameraIntrinsics read_calibration(const std::string& path) {
  const std::string text = io_detail::read_file(path);
  size_t start = text.rfind("\xEF\xBB\xBF", 0) == 0 ? 3 : 0;  // UTF-8 byte-order mark
  while (start < text.size() && std::isspace(static_cast<unsigned char>(text[start]))) ++start;
  const std::string body = text.substr(start);
  if (body.rfind("%YAML:", 0) == 0 || body.rfind("<?xml", 0) == 0 ||
      body.find("!!opencv-matrix") != std::string::npos) {
    return read_file_storage(body, path);
  }
  YAML::Node root;
  std::string yaml_error;
  try {
    root = YAML::Load(body);
  } catch (const YAML::Exception& e) {
    yaml_error = e.what();
  }
  if (root.IsMap()) {
    if (root["camera_matrix"]) return read_ros_camera_info(root, path);
    FlatSettings flat;
    flatten(root, "", flat);
    if (is_orb_settings(flat)) return read_orb_settings(flat, path);
  }
  fail(path, std::string("unrecognised calibration format; ") + kTriedFormats +
                 (yaml_error.empty() ? "" : " (not valid YAML: " + yaml_error + ")"));
}

void write_opencv_calibration(const std::string& path, const CameraIntrinsics& k) {
  const PinholeCamera cam(k);  // refuse to write what no reader would accept
  cv::FileStorage fs(".yml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  fs << "image_width" << k.width << "image_height" << k.height;
  cv::Mat m(3, 3, CV_64F);
  const Eigen::Matrix3d km = cam.camera_matrix();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = km(r, c);
  }
  fs << "camera_matrix" << m;
  cv::Mat d(5, 1, CV_64F);
  for (int i = 0; i < 5; ++i) d.at<double>(i) = k.dist[static_cast<size_t>(i)];
  fs << "distortion_coefficients" << d;
  const std::string text = fs.releaseAndGetString();
  io_detail::write_file(path, {text});
}

void write_ros_camera_info(const std::string& path, const CameraIntrinsics& k, const std::string& camera_name) {
  const PinholeCamera cam(k);
  YAML::Emitter out;
  out.SetDoublePrecision(17);  // round-trips every double exactly
  const auto matrix = [&out](const char* key, int rows, int cols, const std::vector<double>& data) {
    out << YAML::Key << key << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "rows" << YAML::Value << rows << YAML::Key << "cols" << YAML::Value << cols;
    out << YAML::Key << "data" << YAML::Value << YAML::Flow << data;
    out << YAML::EndMap;
  };
  out << YAML::BeginMap;
  out << YAML::Key << "image_width" << YAML::Value << k.width;
  out << YAML::Key << "image_height" << YAML::Value << k.height;
  out << YAML::Key << "camera_name" << YAML::Value << camera_name;
  matrix("camera_matrix", 3, 3, {k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1});
  out << YAML::Key << "distortion_model" << YAML::Value << "plumb_bob";
  matrix("distortion_coefficients", 1, 5, {k.dist.begin(), k.dist.end()});
  matrix("rectification_matrix", 3, 3, {1, 0, 0, 0, 1, 0, 0, 0, 1});
  matrix("projection_matrix", 3, 4, {k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0});
  out << YAML::EndMap;
  if (!out.good()) fail(path, "cannot emit camera_info YAML: " + out.GetLastError());
  io_detail::write_file(path, {out.c_str(), "\n"});
}

CameraIntrinsics read_kitti_calibration(const std::string& path, int width, int height) {
  const std::vector<double> p = parse_numbers(io_detail::read_file(path), path, true);
  if (p.size() != 12) {
    fail(path,
         "expected 12 numbers (the 3x4 projection matrix P0) on the first line, found " + std::to_string(p.size()));
  }
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  set_camera_matrix(k, {p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]}, path, "P0");
  return checked(k, path);
}

CameraIntrinsics read_hamlyn_calibration(const std::string& intrinsic_path, const std::string& distortion_path,
                                         int width, int height) {
  const std::vector<double> m = parse_numbers(io_detail::read_file(intrinsic_path), intrinsic_path);
  if (m.size() != 9) {
    fail(intrinsic_path, "expected a 3x3 intrinsic matrix (9 numbers), found " + std::to_string(m.size()) + " numbers");
  }
  const std::vector<double> d = parse_numbers(io_detail::read_file(distortion_path), distortion_path);
  if (d.size() != 4 && d.size() != 5) {
    fail(distortion_path,
         "expected 4 or 5 distortion coefficients (k1 k2 p1 p2 [k3]), found " + std::to_string(d.size()) + " numbers");
  }
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  set_camera_matrix(k, m, intrinsic_path, "intrinsic matrix");
  k.dist = plumb_bob(d, distortion_path, "distortion");
  return checked(k, intrinsic_path + " + " + distortion_path);
}

CameraIntrinsics read_fxfycxcy(const std::string& path, int width, int height) {
  const std::vector<double> v = parse_numbers(io_detail::read_file(path), path);
  if (v.size() != 4) fail(path, "expected 4 numbers (fx fy cx cy), found " + std::to_string(v.size()));
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx = v[0];
  k.fy = v[1];
  k.cx = v[2];
  k.cy = v[3];
  return checked(k, path);
}

}  // namespace qdslam
