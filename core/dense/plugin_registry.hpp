// Finds, loads and checks the plugin libraries (libqdslam_plugin_<name>.so) and creates matchers,
// outlier filters and denoisers from them by config name (DESIGN.md, "Plugins").
//
// Search path, first match of a name wins: the directories of $QDSLAM_PLUGIN_PATH (colon-separated),
// then the install directory, then the build tree's plugin directory (so uninstalled tools and tests
// work). A library is loaded with dlopen(RTLD_NOW | RTLD_LOCAL) and its descriptor's api_version is
// checked before any other field is read. Libraries are never unloaded: objects they made may
// outlive any registry call. Broken files never crash the process: they are listed with their
// problem, and asking for one of them by name is an Error naming the file.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "core/dense/plugin_api.hpp"

namespace qdslam {

// What the registry found: a loadable plugin, a built-in, or a broken file (problem non-empty).
struct PluginInfo {
  std::string name;  // config name; for a broken file, the name its file name promises
  PluginKind kind = PluginKind::kMatcher;
  std::string version;
  std::string description;
  std::vector<PluginParameter> parameters;
  std::string path;          // the library; empty for built-ins
  bool builtin = false;      // "none" outlier filter / denoiser
  bool uses_neighbour_graph = false;
  std::string problem;       // why the file cannot be used; empty when it can
  std::string shadowed_by;   // set when an earlier directory holds a plugin of the same name
};

class PluginRegistry {
 public:
  // The default search path ($QDSLAM_PLUGIN_PATH, install dir, build dir).
  PluginRegistry();
  // Exactly these directories, in this order (tests, custom deployments).
  explicit PluginRegistry(std::vector<std::string> directories);
  PluginRegistry(const PluginRegistry&) = delete;
  PluginRegistry& operator=(const PluginRegistry&) = delete;
  ~PluginRegistry();

  // The process-wide registry over the default search path.
  static PluginRegistry& instance();
  static std::vector<std::string> default_search_path();
  const std::vector<std::string>& search_path() const { return directories_; }

  // Every plugin file found (loading them all), built-ins first, then by kind and name; broken
  // files and shadowed duplicates are included and marked.
  std::vector<PluginInfo> list() const;
  // Names of the usable plugins (and built-ins) of one kind, sorted.
  std::vector<std::string> names(PluginKind kind) const;
  // The usable plugin `name` of `kind` (loads only what is needed). Throws like create_*.
  PluginInfo info(const std::string& name, PluginKind kind) const;

  // Unknown name, wrong kind or unknown parameter key: ConfigError (naming what exists / is
  // accepted). Broken library (dlopen error, missing entry point, wrong API version, bad fields):
  // Error naming the file. A factory that throws: Error (ConfigError for a bad parameter value)
  // naming the plugin and carrying the original message.
  std::unique_ptr<Matcher> create_matcher(const std::string& name, const MatcherSettings& settings,
                                          const PluginParams& params = {}) const;
  // "none" is built in: keeps every point.
  std::unique_ptr<OutlierFilter> create_outlier_filter(const std::string& name, const OutlierFilterSettings& settings,
                                                       const PluginParams& params = {}) const;
  // "none" is built in: returns the cloud unchanged.
  std::unique_ptr<Denoiser> create_denoiser(const std::string& name, const DenoiserSettings& settings,
                                            const PluginParams& params = {}) const;

  // Forgets what was scanned (libraries stay loaded); the next call looks at the directories again.
  void rescan();

 private:
  struct Entry;  // one plugin file
  void scan_locked() const;
  void load_locked(Entry& e) const;
  const Entry& find_locked(const std::string& name, PluginKind kind) const;
  // Info and descriptor (nullptr for built-ins) of a usable plugin; throws as create_* documents.
  std::pair<PluginInfo, const PluginDescriptor*> resolve(const std::string& name, PluginKind kind) const;

  std::vector<std::string> directories_;
  mutable std::mutex mutex_;
  mutable bool scanned_ = false;
  mutable std::vector<std::unique_ptr<Entry>> entries_;
};

}  // namespace qdslam
