// Command parsing and dispatch (see commands.hpp).
#include "server/commands.hpp"

#include <exception>

#include "core/base/error.hpp"
#include "core/base/log.hpp"

namespace qdslam::server {
namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

std::string command_list() {
  std::string s;
  for (const auto& c : command_specs()) s += (s.empty() ? "" : ", ") + c.name;
  return s;
}

}  // namespace

const std::vector<CommandSpec>& command_specs() {
  static const std::vector<CommandSpec> specs{
      {"reset", "", "forget the map and the dense cloud; tracking starts over"},
      {"finish_exploration", "",
       "end of the exploration sweep: densify what is pending, post-process, publish rt/<ns>/dense_cloud (replies "
       "when it is published)"},
      {"start_densification", "", "densify new keyframe pairs as mapping settles them (the default)"},
      {"stop_densification", "", "stop densifying new keyframe pairs (pairs already scheduled finish)"},
      {"save_map", "path", "write the map file (.qdmap); relative paths are under output.directory"},
      {"save_cloud", "path",
       "write the dense cloud (.ply or .pcd by extension; the post-processed one after finish_exploration)"},
      {"set_matcher", "plugin name", "matcher plugin for pairs densified from now on"},
      {"set_denoiser", "plugin name", "denoiser plugin of the next post-processing (none = off)"},
      {"get_config", "", "the effective configuration as YAML (in the reply's payload)"},
  };
  return specs;
}

transport::CommandReply dispatch_command(ServerControl& control, const transport::Command& command) {
  transport::CommandReply reply;
  reply.request_id = command.request_id;
  reply.client_id = command.client_id;
  std::string name = trim(command.command);
  std::string arg = trim(command.argument);
  if (arg.empty()) {
    const auto blank = name.find_first_of(" \t");
    if (blank != std::string::npos) {
      arg = trim(name.substr(blank));
      name = name.substr(0, blank);
    }
  }
  const CommandSpec* spec = nullptr;
  for (const auto& c : command_specs())
    if (c.name == name) spec = &c;
  if (!spec) {
    reply.message = name.empty() ? "empty command; commands: " + command_list()
                                 : "unknown command '" + name + "'; commands: " + command_list();
    log().warn("command from '{}': {}", command.client_id, reply.message);
    return reply;
  }
  if (spec->argument.empty() && !arg.empty()) {
    reply.message = "command '" + name + "' takes no argument (got '" + arg + "')";
    return reply;
  }
  if (!spec->argument.empty() && arg.empty()) {
    reply.message = "command '" + name + "' needs an argument: " + spec->argument;
    return reply;
  }
  log().info("command from '{}': {}{}", command.client_id, name, arg.empty() ? "" : " " + arg);
  try {
    if (name == "reset")
      reply.message = control.reset();
    else if (name == "finish_exploration")
      reply.message = control.finish_exploration();
    else if (name == "start_densification")
      reply.message = control.start_densification();
    else if (name == "stop_densification")
      reply.message = control.stop_densification();
    else if (name == "save_map")
      reply.message = control.save_map(arg);
    else if (name == "save_cloud")
      reply.message = control.save_cloud(arg);
    else if (name == "set_matcher")
      reply.message = control.set_matcher(arg);
    else if (name == "set_denoiser")
      reply.message = control.set_denoiser(arg);
    else if (name == "get_config") {
      reply.payload = control.effective_config();
      reply.message = "effective configuration in the payload (" + std::to_string(reply.payload.size()) + " bytes)";
    }
    reply.ok = true;
  } catch (const std::exception& e) {
    reply.ok = false;
    reply.message = name + " failed: " + e.what();
  } catch (...) {
    reply.ok = false;
    reply.message = name + " failed: unknown error";
  }
  if (!reply.ok) log().warn("command {}: {}", name, reply.message);
  return reply;
}

}  // namespace qdslam::server
