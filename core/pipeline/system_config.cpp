// Parsing and printing of SystemConfig (the single place where YAML meets module configs).
#include "core/pipeline/system_config.hpp"

namespace qdslam {

SystemConfig load_system_config(const std::string& path) { return load_config_file<SystemConfig>(path); }

SystemConfig parse_system_config(const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source + ": not valid YAML: " + e.what());
  }
  return config_from_yaml<SystemConfig>(root, source);
}

std::string print_system_config(const SystemConfig& cfg) {
  return "# qdslam effective configuration\n" + config_to_yaml(cfg) + "\n";
}

}  // namespace qdslam
