// Plugin discovery, loading and checking (plugin_registry.hpp).
#include "core/dense/plugin_registry.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <tuple>

#include "core/base/error.hpp"
#include "core/dense/plugin_params.hpp"

namespace qdslam {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFilePrefix = "libqdslam_plugin_";
constexpr const char* kFileSuffix = ".so";
constexpr const char* kBuiltinName = "none";

class KeepEverything final : public OutlierFilter {
 public:
  std::vector<std::uint8_t> keep_mask(const PointCloud& cloud, const NeighbourGraph*) const override {
    return std::vector<std::uint8_t>(cloud.size(), 1);
  }
};

class Unchanged final : public Denoiser {
 public:
  PointCloud denoise(const PointCloud& cloud, const NeighbourGraph*) const override { return cloud; }
};

PluginInfo builtin_info(PluginKind kind) {
  PluginInfo info;
  info.name = kBuiltinName;
  info.kind = kind;
  info.version = "built-in";
  info.description = kind == PluginKind::kOutlierFilter ? "keeps every point (outlier removal off)"
                                                        : "returns the cloud unchanged (denoising off)";
  info.builtin = true;
  return info;
}

bool has_builtin(PluginKind kind) { return kind != PluginKind::kMatcher; }

// The plugin name a file name promises: libqdslam_plugin_<name>.so -> <name>; empty if not a plugin file.
std::string name_from_file(const std::string& file) {
  const std::string prefix = kFilePrefix, suffix = kFileSuffix;
  if (file.size() <= prefix.size() + suffix.size()) return {};
  if (file.compare(0, prefix.size(), prefix) != 0) return {};
  if (file.compare(file.size() - suffix.size(), suffix.size(), suffix) != 0) return {};
  return file.substr(prefix.size(), file.size() - prefix.size() - suffix.size());
}

bool valid_kind(PluginKind kind) {
  const int k = static_cast<int>(kind);
  return k >= static_cast<int>(PluginKind::kMatcher) && k <= static_cast<int>(PluginKind::kDenoiser);
}

std::string join_names(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s.empty() ? std::string("none found") : s;
}

std::string plural(PluginKind kind) {
  switch (kind) {
    case PluginKind::kMatcher: return "matchers";
    case PluginKind::kOutlierFilter: return "outlier filters";
    case PluginKind::kDenoiser: return "denoisers";
  }
  return "plugins";
}

std::string singular(PluginKind kind) {
  switch (kind) {
    case PluginKind::kMatcher: return "matcher";
    case PluginKind::kOutlierFilter: return "outlier filter";
    case PluginKind::kDenoiser: return "denoiser";
  }
  return "plugin";
}

std::string with_article(PluginKind kind) {
  return (kind == PluginKind::kOutlierFilter ? "an " : "a ") + singular(kind);
}

}  // namespace

struct PluginRegistry::Entry {
  std::string path;
  bool loaded = false;
  const PluginDescriptor* descriptor = nullptr;  // set when loaded without a problem
  PluginInfo info;                               // name from the file until loaded
};

PluginRegistry::PluginRegistry() : PluginRegistry(default_search_path()) {}

PluginRegistry::PluginRegistry(std::vector<std::string> directories) : directories_(std::move(directories)) {}

PluginRegistry::~PluginRegistry() = default;

PluginRegistry& PluginRegistry::instance() {
  static PluginRegistry registry;
  return registry;
}

std::vector<std::string> PluginRegistry::default_search_path() {
  std::vector<std::string> dirs;
  auto add = [&dirs](const std::string& d) {
    if (!d.empty() && std::find(dirs.begin(), dirs.end(), d) == dirs.end()) dirs.push_back(d);
  };
  if (const char* env = std::getenv("QDSLAM_PLUGIN_PATH")) {
    std::string rest = env;
    std::size_t start = 0;
    while (start <= rest.size()) {
      const std::size_t colon = rest.find(':', start);
      const std::size_t end = colon == std::string::npos ? rest.size() : colon;
      add(rest.substr(start, end - start));
      if (colon == std::string::npos) break;
      start = colon + 1;
    }
  }
  add(QDSLAM_PLUGIN_INSTALL_DIR);
  add(QDSLAM_PLUGIN_BUILD_DIR);
  return dirs;
}

void PluginRegistry::rescan() {
  std::lock_guard lock(mutex_);
  entries_.clear();
  scanned_ = false;
}

void PluginRegistry::scan_locked() const {
  if (scanned_) return;
  scanned_ = true;
  for (const auto& dir : directories_) {
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) continue;  // an absent install or build dir is normal
    std::vector<fs::path> files;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
      if (!name_from_file(it->path().filename().string()).empty()) files.push_back(it->path());
    }
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      auto e = std::make_unique<Entry>();
      e->path = f.string();
      e->info.name = name_from_file(f.filename().string());
      e->info.path = e->path;
      // Same file name in an earlier directory: that one wins ($QDSLAM_PLUGIN_PATH overrides).
      for (const auto& earlier : entries_) {
        if (earlier->info.name == e->info.name && earlier->info.shadowed_by.empty()) {
          e->info.shadowed_by = earlier->path;
          break;
        }
      }
      entries_.push_back(std::move(e));
    }
  }
}

void PluginRegistry::load_locked(Entry& e) const {
  if (e.loaded) return;
  e.loaded = true;
  PluginInfo& info = e.info;
  auto fail = [&info](std::string problem) { info.problem = std::move(problem); };

  dlerror();
  // Never dlclose()d: matchers and filters made by the library may outlive every registry call.
  void* handle = dlopen(e.path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) {
    const char* why = dlerror();
    return fail(std::string("cannot be loaded: ") + (why ? why : "dlopen failed"));
  }
  dlerror();
  void* symbol = dlsym(handle, kPluginEntryPoint);
  if (!symbol) {
    return fail(std::string("has no entry point '") + kPluginEntryPoint + "' (not a qdslam plugin?)");
  }
  using EntryPoint = const PluginDescriptor* (*)();
  EntryPoint entry = nullptr;
  static_assert(sizeof(entry) == sizeof(symbol));
  std::memcpy(&entry, &symbol, sizeof(entry));  // POSIX guarantees this conversion for dlsym results
  const PluginDescriptor* d = nullptr;
  try {
    d = entry();
  } catch (const std::exception& ex) {
    return fail(std::string("entry point threw: ") + ex.what());
  } catch (...) {
    return fail("entry point threw an unknown exception");
  }
  if (!d) return fail("entry point returned no descriptor");
  // The version first: with another version nothing else in the struct can be trusted.
  if (d->api_version != kPluginApiVersion) {
    return fail("was built for plugin API version " + std::to_string(d->api_version) +
                ", this qdslam uses version " + std::to_string(kPluginApiVersion) + " (rebuild the plugin)");
  }
  if (!d->name || !*d->name) return fail("descriptor has no name");
  const std::string declared = d->name;
  if (declared != info.name) {
    return fail("declares the name '" + declared + "' but its file name says '" + info.name +
                "' (the library must be named libqdslam_plugin_" + declared + ".so)");
  }
  if (!valid_kind(d->kind)) return fail("descriptor has an invalid kind " + std::to_string(static_cast<int>(d->kind)));
  if (has_builtin(d->kind) && declared == kBuiltinName) return fail("uses the reserved name 'none'");
  if (!d->version || !*d->version) return fail("descriptor has no version");
  const bool m = d->create_matcher != nullptr, o = d->create_outlier_filter != nullptr,
             n = d->create_denoiser != nullptr;
  const bool factory_ok = (d->kind == PluginKind::kMatcher && m && !o && !n) ||
                          (d->kind == PluginKind::kOutlierFilter && !m && o && !n) ||
                          (d->kind == PluginKind::kDenoiser && !m && !o && n);
  if (!factory_ok) {
    return fail("is " + with_article(d->kind) + " but does not set exactly the " + singular(d->kind) + " factory");
  }
  info.kind = d->kind;
  info.version = d->version;
  info.description = d->description ? d->description : "";
  info.uses_neighbour_graph = d->uses_neighbour_graph;
  if (d->parameters) {
    try {
      info.parameters = d->parameters();
    } catch (const std::exception& ex) {
      return fail(std::string("parameters() threw: ") + ex.what());
    } catch (...) {
      return fail("parameters() threw an unknown exception");
    }
  }
  e.descriptor = d;
}

std::vector<PluginInfo> PluginRegistry::list() const {
  std::lock_guard lock(mutex_);
  scan_locked();
  std::vector<PluginInfo> out = {builtin_info(PluginKind::kOutlierFilter), builtin_info(PluginKind::kDenoiser)};
  for (const auto& e : entries_) {
    if (e->info.shadowed_by.empty()) load_locked(*e);
    out.push_back(e->info);
  }
  std::stable_sort(out.begin(), out.end(), [](const PluginInfo& a, const PluginInfo& b) {
    auto key = [](const PluginInfo& i) {
      return std::make_tuple(!i.problem.empty(), !i.shadowed_by.empty(), !i.builtin, static_cast<int>(i.kind), i.name);
    };
    return key(a) < key(b);
  });
  return out;
}

std::vector<std::string> PluginRegistry::names(PluginKind kind) const {
  std::vector<std::string> out;
  if (has_builtin(kind)) out.push_back(kBuiltinName);
  for (const auto& i : list()) {
    if (!i.builtin && i.kind == kind && i.problem.empty() && i.shadowed_by.empty()) out.push_back(i.name);
  }
  std::sort(out.begin(), out.end());
  return out;
}

const PluginRegistry::Entry& PluginRegistry::find_locked(const std::string& name, PluginKind kind) const {
  scan_locked();
  for (const auto& e : entries_) {
    if (e->info.name != name || !e->info.shadowed_by.empty()) continue;
    load_locked(*e);
    if (!e->info.problem.empty()) {
      throw Error("plugin '" + name + "' (" + e->path + ") " + e->info.problem);
    }
    if (e->info.kind != kind) {
      throw ConfigError("plugin '" + name + "' is " + with_article(e->info.kind) + ", not " + with_article(kind));
    }
    return *e;
  }
  throw ConfigError("unknown " + singular(kind) + " '" + name + "'");
}

PluginInfo PluginRegistry::info(const std::string& name, PluginKind kind) const { return resolve(name, kind).first; }

std::pair<PluginInfo, const PluginDescriptor*> PluginRegistry::resolve(const std::string& name,
                                                                       PluginKind kind) const {
  if (has_builtin(kind) && name == kBuiltinName) return {builtin_info(kind), nullptr};
  try {
    std::lock_guard lock(mutex_);
    const Entry& e = find_locked(name, kind);
    return {e.info, e.descriptor};
  } catch (const ConfigError& e) {
    // Listing the alternatives loads every plugin, so only on this error path.
    std::string dirs;
    for (const auto& d : directories_) dirs += (dirs.empty() ? "" : ":") + d;
    throw ConfigError(std::string(e.what()) + " (" + plural(kind) + " available: " + join_names(names(kind)) +
                      "; searched " + (dirs.empty() ? std::string("no directories") : dirs) + ")");
  }
}

namespace {

// Runs a plugin factory and turns whatever it throws into a qdslam error naming the plugin.
template <class Made, class Factory>
std::unique_ptr<Made> run_factory(const PluginInfo& info, Factory&& factory) {
  std::unique_ptr<Made> made;
  const std::string who = "plugin '" + info.name + "' (" + info.path + ")";
  try {
    made = factory();
  } catch (const ConfigError& e) {
    throw ConfigError("plugin '" + info.name + "': " + e.what());
  } catch (const std::exception& e) {
    throw Error(who + " failed to create its " + singular(info.kind) + ": " + e.what());
  } catch (...) {
    throw Error(who + " failed to create its " + singular(info.kind) + ": unknown exception");
  }
  if (!made) throw Error(who + " returned no " + singular(info.kind));
  return made;
}

}  // namespace

std::unique_ptr<Matcher> PluginRegistry::create_matcher(const std::string& name, const MatcherSettings& settings,
                                                        const PluginParams& params) const {
  const auto [i, d] = resolve(name, PluginKind::kMatcher);
  check_param_keys(name, params, i.parameters);
  return run_factory<Matcher>(i, [&, d = d] { return d->create_matcher(settings, params); });
}

std::unique_ptr<OutlierFilter> PluginRegistry::create_outlier_filter(const std::string& name,
                                                                     const OutlierFilterSettings& settings,
                                                                     const PluginParams& params) const {
  const auto [i, d] = resolve(name, PluginKind::kOutlierFilter);
  check_param_keys(name, params, i.parameters);
  if (i.builtin) return std::make_unique<KeepEverything>();
  return run_factory<OutlierFilter>(i, [&, d = d] { return d->create_outlier_filter(settings, params); });
}

std::unique_ptr<Denoiser> PluginRegistry::create_denoiser(const std::string& name, const DenoiserSettings& settings,
                                                          const PluginParams& params) const {
  const auto [i, d] = resolve(name, PluginKind::kDenoiser);
  check_param_keys(name, params, i.parameters);
  if (i.builtin) return std::make_unique<Unchanged>();
  return run_factory<Denoiser>(i, [&, d = d] { return d->create_denoiser(settings, params); });
}

}  // namespace qdslam
