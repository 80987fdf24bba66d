// Start-up checks (see preflight.hpp).
#include "server/preflight.hpp"

#include <unistd.h>

#include <filesystem>

#include "core/io/calibration.hpp"
#include "server/sources/source_factory.hpp"

namespace qdslam::server {
namespace fs = std::filesystem;
namespace {

void require_file(const std::string& key, const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw ConfigError("config key '" + key + "': file '" + path + "' does not exist");
  if (fs::is_directory(path, ec)) throw ConfigError("config key '" + key + "': '" + path + "' is a folder, not a file");
  if (::access(path.c_str(), R_OK) != 0)
    throw ConfigError("config key '" + key + "': file '" + path + "' is not readable");
}

}  // namespace

void check_config(const ServerConfig& c, const PluginRegistry& registry) {
  const SourceConfig& s = c.source;
  if (!s.calibration.empty()) require_file("source.calibration", s.calibration);
  if (s.calibration.empty() && (s.kind == "v4l2" || s.kind == "libcamera")) {
    throw ConfigError("config key 'source.calibration': value '' is not allowed for source.kind '" + s.kind +
                      "' (cameras ship no calibration: name an OpenCV / ROS camera_info / ORB-SLAM YAML file)");
  }
  if (s.kind == "dataset" || s.kind == "video") {
    std::error_code ec;
    if (!fs::exists(s.path, ec)) throw ConfigError("config key 'source.path': '" + s.path + "' does not exist");
    if (s.kind == "video" && fs::is_directory(s.path, ec)) {
      throw ConfigError("config key 'source.path': '" + s.path + "' is a folder; source.kind 'video' needs a file");
    }
  }
  if (!c.transport.profile_file.empty()) require_file("transport.profile_file", c.transport.profile_file);
  if (c.output.save_map_on_exit || c.output.save_cloud_on_exit) {
    std::error_code ec;
    fs::create_directories(c.output.directory, ec);
    if (ec || ::access(c.output.directory.c_str(), W_OK) != 0) {
      throw ConfigError("config key 'output.directory': '" + c.output.directory + "' cannot be created or written" +
                        (ec ? " (" + ec.message() + ")" : ""));
    }
  }
  if (c.slam.densify.enabled) {
    // Creating each plugin is the complete check: the name, the library, its API version and the
    // plugin's own parameters.
    MatcherSettings ms;
    ms.window = c.slam.densify.window;
    registry.create_matcher(c.slam.densify.matcher, ms, c.slam.densify.matcher_params);
    OutlierFilterSettings fs_settings;
    fs_settings.kappa = c.slam.postprocess.kappa;
    fs_settings.rho = c.slam.postprocess.rho;
    registry.create_outlier_filter(c.slam.postprocess.outlier_filter, fs_settings,
                                   c.slam.postprocess.outlier_filter_params);
    DenoiserSettings ds;
    ds.eta = c.slam.postprocess.eta;
    registry.create_denoiser(c.slam.postprocess.denoiser, ds, c.slam.postprocess.denoiser_params);
  }
}

OpenedSource open_source(const ServerConfig& c) {
  OpenedSource out;
  std::optional<CameraIntrinsics> intrinsics;
  if (!c.source.calibration.empty()) {
    try {
      intrinsics = read_calibration(c.source.calibration);
    } catch (const IoError& e) {
      throw ConfigError(std::string("config key 'source.calibration': ") + e.what());
    }
    out.calibration_origin = c.source.calibration;
  }
  out.source = make_capture_source(c.source);
  out.source->open();
  if (!intrinsics) {
    intrinsics = out.source->calibration();
    out.calibration_origin = "the data set";
  }
  if (!intrinsics) {
    throw ConfigError("config key 'source.calibration': value '' but '" + out.source->description() +
                      "' ships no calibration: name a calibration file");
  }
  const SourceFormat f = out.source->format();
  if (f.width != intrinsics->width || f.height != intrinsics->height) {
    throw ConfigError("the calibration (" + out.calibration_origin + ") is for " + std::to_string(intrinsics->width) +
                      "x" + std::to_string(intrinsics->height) + " but " + out.source->description() + " delivers " +
                      std::to_string(f.width) + "x" + std::to_string(f.height) +
                      " (config keys source.calibration, source.width, source.height)");
  }
  out.intrinsics = *intrinsics;
  return out;
}

}  // namespace qdslam::server
