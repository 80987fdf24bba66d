// The shared stderr logger.
#include "core/base/log.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>

#include "core/base/error.hpp"

namespace qdslam {

spdlog::logger& log() {
  static std::shared_ptr<spdlog::logger> logger = [] {
    auto l = spdlog::stderr_color_mt("qdslam");
    l->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
    return l;
  }();
  return *logger;
}

void set_log_level(const std::string& level) {
  const auto lv = spdlog::level::from_str(level);
  if (lv == spdlog::level::off && level != "off") {
    throw ConfigError("log level '" + level + "' is not one of {trace, debug, info, warn, error, off}");
  }
  log().set_level(lv);
}

}  // namespace qdslam
