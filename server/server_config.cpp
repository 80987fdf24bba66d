// Parsing, cross-field checks and printing of ServerConfig (see server_config.hpp).
#include "server/server_config.hpp"

#include <algorithm>
#include <cctype>

namespace qdslam::server {

void SourceConfig::check() const {
  if ((kind == "dataset" || kind == "video") && path.empty()) {
    throw ConfigError("config key 'source.path': value '' is not allowed for source.kind '" + kind +
                      "' (allowed: the data set folder or video file)");
  }
  if (kind == "v4l2" && device.empty()) {
    throw ConfigError(
        "config key 'source.device': value '' is not allowed for source.kind 'v4l2' (allowed: a "
        "device node such as /dev/video0)");
  }
  if (reconnect_initial_ms > reconnect_max_ms) {
    throw ConfigError("config key 'source.reconnect_initial_ms' (" + std::to_string(reconnect_initial_ms) +
                      ") must not exceed 'source.reconnect_max_ms' (" + std::to_string(reconnect_max_ms) + ")");
  }
}

void TransportConfig::check() const {
  // ROS 2 name rules, so that ros2 topic echo /<namespace>/camera_pose works.
  bool ok = !topic_namespace.empty() && topic_namespace.front() != '/' && topic_namespace.back() != '/' &&
            !std::isdigit(static_cast<unsigned char>(topic_namespace.front()));
  for (std::size_t i = 0; ok && i < topic_namespace.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(topic_namespace[i]);
    ok = std::isalnum(c) || c == '_' || (c == '/' && i > 0 && topic_namespace[i - 1] != '/');
  }
  if (!ok) {
    throw ConfigError("config key 'transport.namespace': value '" + topic_namespace +
                      "' is not a valid ROS 2 namespace (allowed: letters, digits, '_' and inner single '/', not "
                      "starting with a digit)");
  }
  if (!profile.empty() && profile_file.empty()) {
    throw ConfigError("config key 'transport.profile': value '" + profile +
                      "' needs 'transport.profile_file' (the XML file that defines it)");
  }
}

void OpenIgtlinkConfig::check() const {
  const std::vector<std::pair<const char*, const std::string*>> devices = {
      {"pose_device", &pose_device}, {"dense_device", &dense_device}, {"sparse_device", &sparse_device},
      {"path_device", &path_device}, {"image_device", &image_device}, {"status_device", &status_device}};
  for (std::size_t i = 0; i < devices.size(); ++i) {
    const std::string& d = *devices[i].second;
    const bool printable =
        std::all_of(d.begin(), d.end(), [](char c) { return std::isprint(static_cast<unsigned char>(c)); });
    if (d.empty() || d.size() > 20 || !printable)
      throw ConfigError(std::string("config key 'integrations.openigtlink.") + devices[i].first + "': value '" + d +
                        "' is not allowed (allowed: 1 to 20 printable characters, OpenIGTLink's device name)");
  }
  // Receivers tell messages apart by type and device name: the three POLYDATA streams need their own.
  if (dense_device == sparse_device || dense_device == path_device || sparse_device == path_device)
    throw ConfigError("config keys 'integrations.openigtlink.dense_device', 'sparse_device' and 'path_device' are '" +
                      dense_device + "', '" + sparse_device + "', '" + path_device +
                      "' (allowed: three different names: they are all POLYDATA)");
}

void ServerConfig::check() const {
  // A camera cannot wait: with it, tracking must never wait for mapping (DESIGN.md).
  const bool replay_fast = (source.kind == "dataset" || source.kind == "video") && source.pace == "fast";
  if (pipeline.mapping == "sequential" && !replay_fast) {
    throw ConfigError(
        "config key 'pipeline.mapping': value 'sequential' needs a recording read with source.pace "
        "'fast' (source.kind is '" +
        source.kind + "', source.pace '" + source.pace + "'); cameras and paced replays use 'threaded'");
  }
}

ServerConfig load_server_config(const std::string& path) { return load_config_file<ServerConfig>(path); }

ServerConfig parse_server_config(const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source + ": not valid YAML: " + e.what());
  }
  return config_from_yaml<ServerConfig>(root, source);
}

std::string print_server_config(const ServerConfig& cfg) {
  return "# qdslam-server effective configuration\n" + config_to_yaml(cfg) + "\n";
}

std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> out;
  std::string item;
  auto flush = [&] {
    const auto b = item.find_first_not_of(" \t");
    if (b != std::string::npos) out.push_back(item.substr(b, item.find_last_not_of(" \t") - b + 1));
    item.clear();
  };
  for (char c : text) {
    if (c == ',') {
      flush();
    } else {
      item += c;
    }
  }
  flush();
  return out;
}

}  // namespace qdslam::server
