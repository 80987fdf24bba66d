// qdslam-eval cloud: load, initial alignment, evaluate, report (see commands.hpp).
#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/eval/alignment.hpp"
#include "core/eval/eval_input.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "plots.hpp"

namespace qdslam {
namespace {

std::string fmt_number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string lower_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  return ext;
}

struct Initial {
  Sim3 transform;
  std::string source = "identity";
  std::optional<double> landmark_rms;  // residual of the Horn fit
  std::size_t landmarks = 0;
};

Initial initial_alignment(const CloudCommand& c) {
  Initial init;
  if (!c.init_correspondences.empty()) {
    const Correspondences corr = read_correspondences(c.init_correspondences);
    try {
      init.transform = horn_alignment(corr.src, corr.dst, !c.rigid);
    } catch (const InputError& e) {
      throw IoError(c.init_correspondences + ": " + e.what());
    }
    double sq = 0.0;
    for (std::size_t i = 0; i < corr.src.size(); ++i) sq += (init.transform * corr.src[i] - corr.dst[i]).squaredNorm();
    init.landmark_rms = std::sqrt(sq / static_cast<double>(corr.src.size()));
    init.landmarks = corr.src.size();
    init.source = "horn";
  } else if (!c.init_transform.empty()) {
    init.transform = read_sim3_matrix(c.init_transform);
    init.source = "matrix";
  }
  return init;
}

// JET colours from 0 (blue) to the 85th percentile (red): the paper's inlier/outlier split.
void write_aligned(const std::string& path, const PointCloud& input, const CloudEvalResult& r) {
  cv::Mat ramp(1, 256, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<std::uint8_t>(0, i) = static_cast<std::uint8_t>(i);
  cv::Mat lut;
  cv::applyColorMap(ramp, lut, cv::COLORMAP_JET);
  PointCloud out;
  ScalarField error{"error", {}};
  const double top = r.p85 > 0.0 ? r.p85 : 1.0;
  const bool normals = input.has_normals();
  std::vector<ScalarField> fields;
  for (const auto& f : input.scalars)
    if (f.values.size() == input.size() && f.name != "error") fields.push_back({f.name, {}});
  for (std::size_t k = 0; k < r.aligned_points.size(); ++k) {
    const std::size_t src = r.source_index[k];
    out.points.push_back(r.aligned_points[k].cast<float>());
    if (normals) out.normals.push_back((r.transform.R * input.normals[src].cast<double>()).cast<float>());
    const int level = static_cast<int>(std::lround(std::clamp(r.distances[k] / top, 0.0, 1.0) * 255.0));
    const cv::Vec3b bgr = lut.at<cv::Vec3b>(0, level);
    out.colors.push_back({bgr[2], bgr[1], bgr[0]});
    error.values.push_back(static_cast<float>(r.distances[k]));
    for (std::size_t f = 0, g = 0; f < input.scalars.size(); ++f)
      if (input.scalars[f].values.size() == input.size() && input.scalars[f].name != "error")
        fields[g++].values.push_back(input.scalars[f].values[src]);
  }
  out.scalars = std::move(fields);
  out.scalars.push_back(std::move(error));
  write_ply(path, out, PlyFormat::kBinary);
}

void print_sim3(const char* label, const Sim3& T) {
  std::printf("  %-13s scale %s, rotation %s deg, translation (%s, %s, %s)\n", label, fmt_number(T.s).c_str(),
              fmt_number(Eigen::AngleAxisd(T.R).angle() * 180.0 / M_PI).c_str(), fmt_number(T.t.x()).c_str(),
              fmt_number(T.t.y()).c_str(), fmt_number(T.t.z()).c_str());
}

}  // namespace

PointCloud load_cloud(const std::string& path) {
  const std::string ext = lower_extension(path);
  if (ext == ".ply") return read_ply_cloud(path);
  if (ext == ".pcd") return read_pcd(path);
  throw IoError(path + ": unknown point cloud format '" + ext + "' (expected .ply or .pcd)");
}


void run_cloud(const CloudCommand& c) {
  const Initial init = initial_alignment(c);
  std::fprintf(stderr, "qdslam-eval: reading %s and %s\n", c.cloud.c_str(), c.mesh.c_str());
  const PointCloud cloud = load_cloud(c.cloud);
  const TriangleMesh mesh = read_ply_mesh(c.mesh);

  CloudEvalOptions o;
  o.alignment = parse_cloud_alignment(c.align);
  o.initial = init.transform;
  o.icp.max_iterations = c.max_iterations;
  o.icp.inlier_fraction = c.inlier_fraction;
  o.icp.estimate_scale = !c.rigid;
  o.threshold = c.threshold;
  o.coverage_distance = c.coverage_distance;
  o.min_views = c.min_views;
  o.max_surface_motion = c.max_surface_motion;
  o.coverage_samples = c.coverage_samples;
  std::fprintf(stderr, "qdslam-eval: evaluating %zu points against %zu triangles%s\n", cloud.size(), mesh.faces.size(),
               o.alignment == CloudAlignment::kIcp ? " (with ICP)" : "");
  const CloudEvalResult r = evaluate_cloud(cloud, mesh, o);

  std::printf("qdslam-eval cloud\n");
  std::printf("  cloud         %s: %zu points, %zu evaluated, %zu non-finite dropped\n", c.cloud.c_str(),
              r.input_points, r.distances.size(), r.dropped_non_finite);
  if (c.max_surface_motion)
    std::printf("  static only   %zu points left out: their surface moves more than %s\n", r.moving_points,
                fmt_number(*c.max_surface_motion).c_str());
  std::printf("  mesh          %s: %zu vertices, %zu triangles, area %s, box diagonal %s\n", c.mesh.c_str(),
              r.mesh_vertices, r.mesh_triangles, fmt_number(r.coverage.total_area).c_str(),
              fmt_number(r.mesh_bbox_diagonal).c_str());
  std::printf("  initial       %s%s\n", init.source.c_str(),
              init.landmark_rms ? (" (" + std::to_string(init.landmarks) + " landmarks, residual rms " +
                                   fmt_number(*init.landmark_rms) + ")")
                                      .c_str()
                                : "");
  if (r.icp) {
    std::printf("  icp           %d passes, %s, %zu points used, final inlier rms %s\n", r.icp->iterations,
                r.icp->converged ? "converged" : "stopped at the pass limit", r.icp->points_used,
                r.icp->rms_history.empty() ? "-" : fmt_number(r.icp->rms_history.back()).c_str());
  }
  print_sim3("alignment", r.transform);
  std::printf("  distance to the surface (mesh units):\n");
  std::printf("    rmse %s  mean %s  median %s  p85 %s  max %s\n", fmt_number(r.distance.rmse).c_str(),
              fmt_number(r.distance.mean).c_str(), fmt_number(r.distance.median).c_str(), fmt_number(r.p85).c_str(),
              fmt_number(r.distance.max).c_str());
  std::printf("    rmse of the 85 %% closest points %s\n", fmt_number(r.rmse_below_p85).c_str());
  std::printf("    within threshold %s: %s %% of the points\n", fmt_number(r.threshold).c_str(),
              fmt_number(100.0 * r.fraction_within).c_str());
  std::printf(
      "  coverage      %s %% of the %s%ssurface within %s of a point (%zu samples, area %s)\n",
      fmt_number(100.0 * r.coverage.fraction).c_str(), c.max_surface_motion ? "static " : "",
      r.coverage.min_views > 0 ? ("well-seen (>= " + std::to_string(r.coverage.min_views) + " views) ").c_str() : "",
      fmt_number(r.coverage.distance).c_str(), r.coverage.samples, fmt_number(r.coverage.eligible_area).c_str());

  if (!c.json.empty()) {
    nlohmann::json j = r;
    j["command"] = "cloud";
    j["inputs"] = {{"cloud", c.cloud},
                   {"mesh", c.mesh},
                   {"init_correspondences",
                    c.init_correspondences.empty() ? nlohmann::json() : nlohmann::json(c.init_correspondences)},
                   {"init_transform", c.init_transform.empty() ? nlohmann::json() : nlohmann::json(c.init_transform)}};
    j["alignment"]["initial_source"] = init.source;
    j["alignment"]["landmarks"] = init.landmarks;
    j["alignment"]["landmark_rms"] = init.landmark_rms ? nlohmann::json(*init.landmark_rms) : nlohmann::json();
    write_json_file(c.json, j);
    std::printf("  wrote %s\n", c.json.c_str());
  }
  if (!c.plot.empty()) {
    write_cloud_error_plot(c.plot, r);
    std::printf("  wrote %s\n", c.plot.c_str());
  }
  if (!c.aligned_output.empty()) {
    write_aligned(c.aligned_output, cloud, r);
    std::printf("  wrote %s\n", c.aligned_output.c_str());
  }
}

}  // namespace qdslam
