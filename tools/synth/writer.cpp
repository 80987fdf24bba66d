// Output files of a synthetic sequence and their documentation.
#include "tools/synth/writer.hpp"

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/base/error.hpp"
#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"

namespace qdslam::synth {
namespace fs = std::filesystem;

std::string frame_file_name(int index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06d.png", index);
  return buf;
}

cv::Mat depth_to_u16(const cv::Mat& depth_mm) {
  cv::Mat out(depth_mm.size(), CV_16U);
  for (int y = 0; y < depth_mm.rows; ++y) {
    const float* s = depth_mm.ptr<float>(y);
    auto* d = out.ptr<std::uint16_t>(y);
    for (int x = 0; x < depth_mm.cols; ++x) {
      const double v = std::round(s[x] / kDepthUnitMm);
      d[x] = (v > 0.0 && v <= 65535.0) ? static_cast<std::uint16_t>(v) : 0;
    }
  }
  return out;
}

TriangleMesh make_surface(const Scene& scene, const TissueTexture& texture, const std::vector<std::uint32_t>& views) {
  TriangleMesh m = scene.mesh();
  m.colors.resize(m.vertices.size());
  ScalarField f{"views", std::vector<float>(m.vertices.size(), 0.0f)};
  for (std::size_t i = 0; i < m.vertices.size(); ++i) {
    const Eigen::Vector3f a = texture.albedo(m.vertices[i].x(), m.vertices[i].y());
    m.colors[i] = {linear_to_srgb8(a.x()), linear_to_srgb8(a.y()), linear_to_srgb8(a.z())};
    if (i < views.size()) f.values[i] = static_cast<float>(views[i]);
  }
  m.scalars.push_back(std::move(f));
  return m;
}

SequenceWriter::SequenceWriter(const SynthConfig& config) : config_(config) {
  std::error_code ec;
  for (const std::string sub : {"frames", config.depth ? "depth" : "", config.writes_masks() ? "masks" : ""}) {
    const fs::path dir = sub.empty() ? fs::path(config.output) : fs::path(config.output) / sub;
    fs::create_directories(dir, ec);
    if (ec || !fs::is_directory(dir)) {
      throw IoError("cannot create output directory '" + dir.string() + "': " + (ec ? ec.message() : "not a directory"));
    }
  }
}

std::string SequenceWriter::path(const std::string& name) const { return (fs::path(config_.output) / name).string(); }

void SequenceWriter::write_png(const std::string& file, const cv::Mat& image) const {
  // An explicit level also switches libpng to adaptive filtering, which is 2-3x slower.
  std::vector<int> params;
  if (config_.png_compression >= 0) params = {cv::IMWRITE_PNG_COMPRESSION, config_.png_compression};
  bool ok = false;
  try {
    ok = cv::imwrite(file, image, params);
  } catch (const cv::Exception& e) {
    throw IoError("cannot write '" + file + "': " + e.what());
  }
  if (!ok) throw IoError("cannot write '" + file + "'");
}

void SequenceWriter::write_frame(int index, const cv::Mat& bgr) const {
  write_png(path("frames/" + frame_file_name(index)), bgr);
}

void SequenceWriter::write_depth(int index, const cv::Mat& depth_mm) const {
  write_png(path("depth/" + frame_file_name(index)), depth_to_u16(depth_mm));
}

void SequenceWriter::write_mask(int index, const cv::Mat& mask) const {
  write_png(path("masks/" + frame_file_name(index)), mask);
}

void SequenceWriter::write_groundtruth(const Trajectory& poses) const { write_tum(path("groundtruth.tum"), poses); }

void SequenceWriter::write_calibration(const CameraIntrinsics& k) const {
  write_opencv_calibration(path("calibration.yaml"), k);
  write_ros_camera_info(path("camera_info.yaml"), k, "laparoscope");
}

void SequenceWriter::write_given_calibration(const CameraIntrinsics& k) const {
  write_opencv_calibration(path("calibration_given.yaml"), k);
  write_ros_camera_info(path("camera_info_given.yaml"), k, "laparoscope");
}

void SequenceWriter::write_surface(const TriangleMesh& surface) const {
  write_ply(path("surface.ply"), surface, PlyFormat::kBinary);
}

void SequenceWriter::write_text(const std::string& name, const std::string& text) const {
  const std::string file = path(name);
  std::ofstream f(file);
  if (!f) throw IoError("cannot write '" + file + "'");
  f << text;
  if (!f) throw IoError("error while writing '" + file + "'");
}

void SequenceWriter::write_readme(const CameraIntrinsics& k, const Scene& scene, double exposure,
                                  double smooth_fraction, std::size_t seen_vertices,
                                  const std::string& clinical) const {
  const SynthConfig& c = config_;
  std::ostringstream o;
  o.precision(10);
  o << "qdslam-synth synthetic laparoscopy sequence\n"
    << "============================================\n\n"
    << "Command line: " << (c.command_line.empty() ? std::string("(library call)") : c.command_line) << "\n"
    << "Seed: " << c.seed << " (the same seed and options reproduce every file byte for byte)\n"
    << "Frames: " << c.frames << " at " << c.fps << " fps, image " << c.width << "x" << c.height << "\n"
    << "Options: noise sigma " << c.noise << " grey levels, supersampling " << c.supersample << "x" << c.supersample
    << " (adaptive: on silhouettes and highlights; elsewhere one ray per pixel with mip-mapped texture), motion blur ";
  if (c.motion_blur) {
    o << "on (" << c.blur_samples << " sub-frames over " << c.shutter
      << " of the frame interval, centred on the frame time, which is the pose in groundtruth.tum)";
  } else {
    o << "off";
  }
  o
    << ", vignetting " << (c.vignetting ? "on" : "off") << ", circular field of view "
    << (c.circular_fov ? "on" : "off") << ", horizontal FOV " << c.hfov_deg << " deg\n\n";

  o << "Units and conventions\n---------------------\n"
    << "* Lengths in millimetres everywhere (poses, surface, depth).\n"
    << "* World frame: x, y span the cavity floor, z points up out of the tissue.\n"
    << "* Camera frame (OpenCV): x right, y down, z forward along the optical axis.\n"
    << "* Poses are T_w_c: p_world = R * p_camera + t (the camera centre is t).\n"
    << "* Pixel coordinates (OpenCV): the centre of pixel (u, v) is at (u, v), origin top-left.\n\n";

  o << "Files\n-----\n"
    << "frames/NNNNNN.png   8-bit RGB images (PNG), frame i taken at t = i / fps.\n"
    << "groundtruth.tum     one pose per frame: 't tx ty tz qx qy qz qw', T_w_c, t in seconds.\n"
    << "calibration.yaml    OpenCV FileStorage calibration (camera_matrix, distortion_coefficients\n"
    << "                    k1 k2 p1 p2 k3, image_width, image_height).\n"
    << "camera_info.yaml    the same calibration as a ROS sensor_msgs/CameraInfo (plumb_bob).\n"
    << "surface.ply         binary PLY of the ground-truth surface in mm: the triangle mesh that was\n"
    << "                    rendered (" << scene.mesh().vertices.size() << " vertices, " << scene.mesh().faces.size()
    << " faces, grid spacing " << scene.spacing() << " mm),\n"
    << "                    per-vertex normal, colour (surface albedo, sRGB) and float 'views' = number\n"
    << "                    of frames in which the vertex is inside the image, faces the camera and is\n"
    << "                    not occluded (" << seen_vertices << " vertices have views > 0). Restrict\n"
    << "                    coverage / completeness measures to views > 0.\n";
  if (c.depth) {
    o << "depth/NNNNNN.png    16-bit PNG depth per frame: camera-frame z (along the optical axis, not the\n"
      << "                    ray length) of the surface through each pixel centre, in units of "
      << kDepthUnitMm << " mm\n"
      << "                    (z_mm = value * " << kDepthUnitMm << "); 0 = no surface.\n";
  }
  o << "README.txt          this file.\n\n";

  o << "Camera\n------\n"
    << "fx " << k.fx << "  fy " << k.fy << "  cx " << k.cx << "  cy " << k.cy << "\n"
    << "distortion k1 k2 p1 p2 k3: " << k.dist[0] << " " << k.dist[1] << " " << k.dist[2] << " " << k.dist[3] << " "
    << k.dist[4] << "\n"
    << "With distortion, every pixel was rendered along the exact ray given by undistorting it with\n"
    << "these coefficients, so projecting surface points with the calibration lands where they appear.\n\n";

  o << "Scene and image formation\n-------------------------\n"
    << "An abdominal cavity: organ-like lobes (liver, gallbladder, stomach, bowel loops) merged by a\n"
    << "smooth maximum over a gently undulating floor, with walls rising at the edges. The tissue\n"
    << "texture is procedural and a function of the world position: organ colours, colour noise,\n"
    << "vessel networks of several widths, fatty patches and low-texture regions (about "
    << static_cast<int>(std::lround(100.0 * smooth_fraction)) << "% of the floor).\n"
    << "The light is at the camera tip: diffuse albedo * cos / r^2, wet Blinn-Phong highlights (they\n"
    << "move with the camera), a little ambient light; fixed exposure " << exposure << " (chosen from the\n"
    << "median viewing distance), soft-shoulder tone curve, sRGB encoding, additive Gaussian noise.\n"
    << "The trajectory is a smooth exploration sweep 60-150 mm from the tissue, lateral translation\n"
    << "with depth changes, pan/tilt and a little roll; it never rotates in place.\n";
  o << clinical;

  const std::string file = path("README.txt");
  std::ofstream f(file);
  if (!f) throw IoError("cannot write '" + file + "'");
  f << o.str();
  if (!f) throw IoError("error while writing '" + file + "'");
}

}  // namespace qdslam::synth
