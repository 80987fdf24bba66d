// The command topic (rt/<ns>/command): the commands the server understands, their arguments, and
// the dispatcher that turns a Command into a call on the running server and a CommandReply.
// A command that is unknown, lacks its argument or has one it does not take, or fails, gets an
// error reply naming what was wrong; the dispatcher never lets an exception out.
#pragma once

#include <string>
#include <vector>

#include "transport/slam_topics.hpp"

namespace qdslam::server {

// What the commands act on (the running pipeline). Each returns a human-readable result and
// throws qdslam::Error (or any std::exception) on failure.
class ServerControl {
 public:
  virtual ~ServerControl() = default;
  virtual std::string reset() = 0;
  virtual std::string finish_exploration() = 0;
  virtual std::string start_densification() = 0;
  virtual std::string stop_densification() = 0;
  virtual std::string save_map(const std::string& path) = 0;
  virtual std::string save_cloud(const std::string& path) = 0;
  virtual std::string set_matcher(const std::string& name) = 0;
  virtual std::string set_denoiser(const std::string& name) = 0;
  // The effective configuration as YAML (reply payload of get_config).
  virtual std::string effective_config() const = 0;
};

struct CommandSpec {
  std::string name;
  std::string argument;  // what the argument is ("path", "plugin name"); empty = takes none
  std::string doc;
};
const std::vector<CommandSpec>& command_specs();

// Runs one command. The command may also carry its argument after a blank ("save_map /tmp/m.qdmap")
// when `argument` is empty. request_id and client_id are copied into the reply.
transport::CommandReply dispatch_command(ServerControl& control, const transport::Command& command);

}  // namespace qdslam::server
