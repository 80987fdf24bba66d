// Logging: spdlog to stderr (journald picks it up for the daemon), one shared logger.
#pragma once

#include <spdlog/spdlog.h>

#include <string>

namespace qdslam {

// The process-wide logger ("qdslam"), created on first use, writing to stderr.
spdlog::logger& log();

// Sets the level from a name: trace, debug, info, warn, error, off. Throws ConfigError otherwise.
void set_log_level(const std::string& level);

}  // namespace qdslam
