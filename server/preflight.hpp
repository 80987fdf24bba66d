// Checks run before the server starts anything (and all that --check-config does): every file the
// config names exists, the plugins it names load and accept their parameters, the source opens,
// and the calibration is for the size the source delivers. Errors name the key, the value and the
// file, so that a wrong config never gets as far as a half-started server.
#pragma once

#include <memory>
#include <string>

#include "core/dense/plugin_registry.hpp"
#include "core/geometry/camera.hpp"
#include "server/server_config.hpp"
#include "server/sources/reconnecting_source.hpp"

namespace qdslam::server {

// Files (calibration, transport profile, data set path), the output folder, and the plugins when
// densification is on. Throws ConfigError (exit code 1).
void check_config(const ServerConfig& config, const PluginRegistry& registry);

struct OpenedSource {
  std::unique_ptr<ReconnectingSource> source;
  CameraIntrinsics intrinsics;
  std::string calibration_origin;  // the file, or "the data set"
};

// A source that does not open throws IoError (exit code 2): a missing device, no libcamera camera,
// an unreadable data set. A calibration that is missing or does not match the frame size throws
// ConfigError (exit code 1).
OpenedSource open_source(const ServerConfig& config);

}  // namespace qdslam::server
