// qdslam-plugins: lists what the plugin registry finds — every matcher, outlier filter and
// denoiser with its version, file and parameters (defaults and docs), the built-ins, and the
// files that cannot be used with the reason — so that a config's plugin names and *_params keys
// can be checked against what is installed.
#include <CLI/CLI.hpp>
#include <iostream>
#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/dense/plugin_registry.hpp"

using namespace qdslam;

namespace {

nlohmann::json to_json(const PluginInfo& i) {
  nlohmann::json j;
  j["name"] = i.name;
  if (i.problem.empty()) {
    j["kind"] = to_string(i.kind);
    j["version"] = i.version;
    j["description"] = i.description;
    j["uses_neighbour_graph"] = i.uses_neighbour_graph;
    nlohmann::json params = nlohmann::json::array();
    for (const auto& p : i.parameters) params.push_back({{"name", p.name}, {"default", p.default_value}, {"doc", p.doc}});
    j["parameters"] = params;
  }
  j["builtin"] = i.builtin;
  j["path"] = i.path;
  if (!i.problem.empty()) j["problem"] = i.problem;
  if (!i.shadowed_by.empty()) j["shadowed_by"] = i.shadowed_by;
  return j;
}

void print_text(const std::vector<PluginInfo>& list, const std::vector<std::string>& path) {
  std::cout << "search path (first match of a name wins):\n";
  for (const auto& d : path) std::cout << "  " << d << "\n";
  for (const PluginKind kind : {PluginKind::kMatcher, PluginKind::kOutlierFilter, PluginKind::kDenoiser}) {
    std::cout << "\n" << to_string(kind) << ":\n";
    for (const auto& i : list) {
      if (i.kind != kind || !i.problem.empty() || !i.shadowed_by.empty()) continue;
      std::cout << "  " << i.name << "  " << (i.builtin ? std::string("(built in)") : i.version + "  " + i.path) << "\n";
      std::cout << "      " << i.description << "\n";
      if (i.uses_neighbour_graph) std::cout << "      reads the shared kNN graph\n";
      for (const auto& p : i.parameters) std::cout << "      " << p.name << " = " << p.default_value << "  -- " << p.doc << "\n";
    }
  }
  bool header = false;
  for (const auto& i : list) {
    if (i.shadowed_by.empty()) continue;
    if (!header) std::cout << "\nshadowed (an earlier directory has the same name):\n";
    header = true;
    std::cout << "  " << i.path << "  (used instead: " << i.shadowed_by << ")\n";
  }
  header = false;
  for (const auto& i : list) {
    if (i.problem.empty() || !i.shadowed_by.empty()) continue;
    if (!header) std::cout << "\nbroken (not usable):\n";
    header = true;
    std::cout << "  " << i.path << ": " << i.problem << "\n";
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "List the qdslam plugins (matchers, outlier filters, denoiser) the registry finds in $QDSLAM_PLUGIN_PATH, the "
      "install directory and the build tree, with their parameters; and the plugin files that cannot be loaded, "
      "with the reason."};
  bool json = false, check = false;
  std::vector<std::string> dirs;
  app.add_flag("--json", json, "print the list as JSON");
  app.add_option("--dir", dirs, "search only these directories (in this order) instead of the default path");
  app.add_flag("--check", check, "exit 1 if any plugin file in the search path is broken");
  CLI11_PARSE(app, argc, argv);
  try {
    const PluginRegistry custom(dirs);
    const PluginRegistry& registry = dirs.empty() ? PluginRegistry::instance() : custom;
    const std::vector<PluginInfo> list = registry.list();
    if (json) {
      nlohmann::json j;
      j["search_path"] = registry.search_path();
      j["plugins"] = nlohmann::json::array();
      for (const auto& i : list) j["plugins"].push_back(to_json(i));
      std::cout << j.dump(2) << "\n";
    } else {
      print_text(list, registry.search_path());
    }
    if (check) {
      for (const auto& i : list)
        if (!i.problem.empty() && i.shadowed_by.empty()) return 1;
    }
  } catch (const Error& e) {
    std::cerr << "qdslam-plugins: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
