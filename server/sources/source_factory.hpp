// Builds the capture source `source.kind` names, wrapped for reconnection and health reporting.
#pragma once

#include <memory>

#include "server/server_config.hpp"
#include "server/sources/reconnecting_source.hpp"

namespace qdslam::server {

// Nothing is opened yet: call open() (a failure there is a start-up error).
std::unique_ptr<ReconnectingSource> make_capture_source(const SourceConfig& config);

}  // namespace qdslam::server
