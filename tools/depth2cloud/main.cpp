// qdslam-depth2cloud: back-projects the depth maps of a sequence (qdslam-synth --depth layout)
// with their poses into one coloured point cloud in world coordinates. It is the reference a
// densification result can be compared with, and a check that depth, poses, intrinsics and the
// surface mesh of a sequence agree (the demo evaluates it against surface.ply).
#include <CLI/CLI.hpp>
#include <filesystem>
#include <iostream>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.hpp"
#include "core/geometry/camera.hpp"
#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "tools/common/progress.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

std::vector<fs::path> sorted_pngs(const fs::path& dir) {
  if (!fs::is_directory(dir)) throw IoError("depth folder '" + dir.string() + "' does not exist (generate with --depth)");
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".png") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Fuse a sequence's depth maps (16-bit PNG) and poses into a world-frame PLY point cloud"};
  std::string sequence, output;
  int stride = 10, pixel_step = 2;
  double depth_scale = 0.01;
  bool ascii = false;
  app.add_option("--sequence", sequence, "sequence folder with depth/, frames/, groundtruth.tum, calibration.yaml")
      ->required();
  app.add_option("--output", output, "output PLY file")->required();
  app.add_option("--stride", stride, "use every N-th frame")->check(CLI::Range(1, 100000));
  app.add_option("--pixel-step", pixel_step, "use every N-th pixel in x and y")->check(CLI::Range(1, 64));
  app.add_option("--depth-scale", depth_scale, "millimetres per depth unit (qdslam-synth: 0.01)")
      ->check(CLI::PositiveNumber);
  app.add_flag("--ascii", ascii, "write ASCII PLY instead of binary");
  CLI11_PARSE(app, argc, argv);

  try {
    const fs::path dir(sequence);
    const Trajectory poses = read_tum((dir / "groundtruth.tum").string());
    const PinholeCamera camera(read_calibration((dir / "calibration.yaml").string()));
    const std::vector<fs::path> depths = sorted_pngs(dir / "depth");
    if (depths.size() != poses.size()) {
      throw IoError("'" + (dir / "depth").string() + "' holds " + std::to_string(depths.size()) +
                    " depth maps but groundtruth.tum has " + std::to_string(poses.size()) + " poses");
    }
    // Rays depend only on the pixel: compute them once.
    const int w = camera.width(), h = camera.height();
    std::vector<Eigen::Vector3d> rays(static_cast<size_t>(w) * static_cast<size_t>(h), Eigen::Vector3d::Zero());
    for (int v = 0; v < h; v += pixel_step)
      for (int u = 0; u < w; u += pixel_step)
        if (auto r = camera.unproject({u, v})) rays[static_cast<size_t>(v) * w + u] = *r;

    PointCloud cloud;
    tools::Progress progress(50);
    std::size_t done = 0;
    for (size_t i = 0; i < depths.size(); i += static_cast<size_t>(stride)) {
      const cv::Mat depth = cv::imread(depths[i].string(), cv::IMREAD_UNCHANGED);
      if (depth.empty() || depth.type() != CV_16UC1 || depth.cols != w || depth.rows != h) {
        throw IoError("'" + depths[i].string() + "' is not a " + std::to_string(w) + "x" + std::to_string(h) +
                      " 16-bit depth PNG");
      }
      const fs::path colour_path = dir / "frames" / depths[i].filename();
      const cv::Mat colour = cv::imread(colour_path.string(), cv::IMREAD_COLOR);
      const SE3d& T_w_c = poses[i].T_w_c;
      for (int v = 0; v < h; v += pixel_step) {
        for (int u = 0; u < w; u += pixel_step) {
          const std::uint16_t d = depth.at<std::uint16_t>(v, u);
          const Eigen::Vector3d& ray = rays[static_cast<size_t>(v) * w + u];
          if (d == 0 || ray.z() == 0.0) continue;
          const Eigen::Vector3d p_w = T_w_c * (ray * (d * depth_scale));
          cloud.points.push_back(p_w.cast<float>());
          if (!colour.empty()) {
            const cv::Vec3b c = colour.at<cv::Vec3b>(v, u);
            cloud.colors.push_back({c[2], c[1], c[0]});
          }
        }
      }
      progress.update(++done, "frame " + std::to_string(i + 1) + "/" + std::to_string(depths.size()) + ", " +
                                 std::to_string(cloud.size()) + " points");
    }
    progress.done();
    if (cloud.colors.size() != cloud.points.size()) cloud.colors.clear();
    write_ply(output, cloud, ascii ? PlyFormat::kAscii : PlyFormat::kBinary);
    std::cout << "wrote " << cloud.size() << " points to " << output << "\n";
  } catch (const Error& e) {
    std::cerr << "qdslam-depth2cloud: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
