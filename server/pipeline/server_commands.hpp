// The server's command handler: what rt/<ns>/command (commands.hpp), SIGHUP and the end of a run
// do to a running ServerPipeline. It holds no pipeline state of its own: it acts through the
// pipeline's thread-safe methods (the config, the settled map, the dense controller, the
// publishing stage), so a command may run on the command thread while frames are tracked.
#pragma once

#include <mutex>
#include <string>
#include <vector>

#include "server/commands.hpp"
#include "server/server_config.hpp"

namespace qdslam::server {

class ServerPipeline;

class ServerCommands final : public ServerControl {
 public:
  explicit ServerCommands(ServerPipeline& pipeline) : p_(pipeline) {}

  std::string reset() override;
  // Settles the map, densifies what is pending, post-processes and publishes the dense cloud.
  // One at a time (a second call waits); the pipeline calls it when a finite source ends.
  std::string finish_exploration() override;
  std::string start_densification() override;
  std::string stop_densification() override;
  std::string save_map(const std::string& path) override;
  std::string save_cloud(const std::string& path) override;
  std::string set_matcher(const std::string& name) override;
  std::string set_denoiser(const std::string& name) override;
  std::string effective_config() const override;

  // SIGHUP: applies the safe part of a re-read config (log level, densification plugins and
  // post-processing settings); returns a summary, including what needs a restart.
  std::string reload(const ServerConfig& config);
  // output.save_map_on_exit / save_cloud_on_exit, after the run. Returns what was written.
  std::vector<std::string> save_on_exit();

 private:
  // Relative paths are under output.directory; the folder is created.
  std::string resolve_output_path(const std::string& path) const;

  ServerPipeline& p_;
  std::mutex finish_mutex_;  // one finish_exploration at a time
};

}  // namespace qdslam::server
