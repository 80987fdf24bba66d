// PluginRegistry against the real plugins of the build tree and the deliberately broken ones of
// tests/dense_plugins: listing, creation, built-ins, unknown names and keys, broken libraries,
// failing factories, search-path order and shadowing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "core/base/error.hpp"
#include "core/dense/plugin_registry.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

const std::string kRealDir = std::string(QDSLAM_BINARY_DIR) + "/plugins";
const std::string kBrokenDir = std::string(QDSLAM_BINARY_DIR) + "/tests/dense_plugins";

// The message of the exception `f` throws as E (fails the test when it throws nothing or another type).
template <class E, class F>
std::string message_of(F&& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
    return {};
  }
  ADD_FAILURE() << "no exception";
  return {};
}

const PluginInfo* find(const std::vector<PluginInfo>& list, const std::string& name) {
  for (const auto& i : list)
    if (i.name == name) return &i;
  return nullptr;
}

TEST(PluginRegistry, ListsTheRealPlugins) {
  const PluginRegistry registry({kRealDir});
  const auto list = registry.list();
  struct Expected {
    const char* name;
    PluginKind kind;
    bool graph;
  };
  for (const Expected e : {Expected{"ncc", PluginKind::kMatcher, false}, Expected{"zncc_grad", PluginKind::kMatcher, false},
                           Expected{"sor", PluginKind::kOutlierFilter, false},
                           Expected{"fast_sor", PluginKind::kOutlierFilter, true},
                           Expected{"mls", PluginKind::kDenoiser, false}, Expected{"fast_mls", PluginKind::kDenoiser, true}}) {
    const PluginInfo* i = find(list, e.name);
    ASSERT_NE(i, nullptr) << e.name << " not found in " << kRealDir << " (build the plugins first)";
    EXPECT_EQ(i->kind, e.kind) << e.name;
    EXPECT_EQ(i->uses_neighbour_graph, e.graph) << e.name;
    EXPECT_TRUE(i->problem.empty()) << e.name << ": " << i->problem;
    EXPECT_EQ(i->path, kRealDir + "/libqdslam_plugin_" + e.name + ".so");
    EXPECT_FALSE(i->version.empty());
    EXPECT_FALSE(i->description.empty());
  }
  // Built-ins come first and have no file.
  ASSERT_GE(list.size(), 2u);
  EXPECT_TRUE(list[0].builtin && list[1].builtin);
  EXPECT_EQ(list[0].name, "none");
  EXPECT_TRUE(list[0].path.empty());
  const PluginInfo* mls = find(list, "mls");
  ASSERT_NE(mls, nullptr);
  std::vector<std::string> keys;
  for (const auto& p : mls->parameters) keys.push_back(p.name + "=" + p.default_value);
  EXPECT_THAT(keys, ::testing::UnorderedElementsAre("order=1", "radius=0", "threads=0"));
}

TEST(PluginRegistry, NamesPerKindIncludeTheBuiltIn) {
  const PluginRegistry registry({kRealDir});
  EXPECT_THAT(registry.names(PluginKind::kDenoiser), ::testing::IsSupersetOf({"none", "mls", "fast_mls"}));
  EXPECT_THAT(registry.names(PluginKind::kOutlierFilter), ::testing::IsSupersetOf({"none", "sor", "fast_sor"}));
  EXPECT_THAT(registry.names(PluginKind::kMatcher), ::testing::Not(::testing::Contains("none")));
}

TEST(PluginRegistry, CreatesOneOfEachKind) {
  const PluginRegistry registry({kRealDir});
  EXPECT_NE(registry.create_matcher("zncc_grad", MatcherSettings{}), nullptr);
  EXPECT_NE(registry.create_matcher("ncc", MatcherSettings{}), nullptr);
  EXPECT_NE(registry.create_outlier_filter("fast_sor", OutlierFilterSettings{}), nullptr);
  EXPECT_NE(registry.create_denoiser("mls", DenoiserSettings{}, {{"order", "2"}}), nullptr);
}

TEST(PluginRegistry, NoneIsAPassThrough) {
  const PluginRegistry registry({"/nonexistent/dir"});  // built-ins need no directory
  PointCloud c;
  c.points = {{1, 2, 3}, {4, 5, 6}};
  c.colors = {{1, 2, 3}, {4, 5, 6}};
  const auto filter = registry.create_outlier_filter("none", OutlierFilterSettings{});
  EXPECT_EQ(filter->keep_mask(c, nullptr), (std::vector<std::uint8_t>{1, 1}));
  const auto denoiser = registry.create_denoiser("none", DenoiserSettings{});
  const PointCloud out = denoiser->denoise(c, nullptr);
  EXPECT_EQ(out.points, c.points);
  EXPECT_EQ(out.colors, c.colors);
  EXPECT_TRUE(registry.info("none", PluginKind::kDenoiser).builtin);
  // ... but there is no built-in matcher.
  EXPECT_THAT(message_of<ConfigError>([&] { registry.create_matcher("none", MatcherSettings{}); }),
              HasSubstr("unknown matcher 'none'"));
}

TEST(PluginRegistry, UnknownNameListsWhatExistsOfThatKind) {
  const PluginRegistry registry({kRealDir});
  const std::string m = message_of<ConfigError>([&] { registry.create_denoiser("mlss", DenoiserSettings{}); });
  EXPECT_THAT(m, HasSubstr("unknown denoiser 'mlss'"));
  EXPECT_THAT(m, HasSubstr("fast_mls, mls, none"));
  EXPECT_THAT(m, HasSubstr(kRealDir));  // where it looked
  EXPECT_THAT(m, ::testing::Not(HasSubstr("fast_sor")));  // only denoisers are offered
}

TEST(PluginRegistry, WrongKindIsAConfigError) {
  const PluginRegistry registry({kRealDir});
  const std::string m = message_of<ConfigError>([&] { registry.create_denoiser("sor", DenoiserSettings{}); });
  EXPECT_THAT(m, HasSubstr("'sor' is an outlier filter, not a denoiser"));
}

TEST(PluginRegistry, UnknownParameterNamesPluginKeyAndAcceptedKeys) {
  const PluginRegistry registry({kRealDir});
  const std::string m =
      message_of<ConfigError>([&] { registry.create_denoiser("mls", DenoiserSettings{}, {{"radus", "2"}}); });
  EXPECT_THAT(m, HasSubstr("'mls'"));
  EXPECT_THAT(m, HasSubstr("'radus'"));
  EXPECT_THAT(m, HasSubstr("order, radius, threads"));
  const std::string none =
      message_of<ConfigError>([&] { registry.create_outlier_filter("fast_sor", OutlierFilterSettings{}, {{"k", "2"}}); });
  EXPECT_THAT(none, HasSubstr("accepted: none"));
}

TEST(PluginRegistry, BadParameterValueFromInsideThePluginIsAConfigError) {
  // Thrown as ConfigError in the plugin library, caught as ConfigError here.
  const PluginRegistry registry({kRealDir});
  const std::string m =
      message_of<ConfigError>([&] { registry.create_denoiser("mls", DenoiserSettings{}, {{"order", "9"}}); });
  EXPECT_THAT(m, HasSubstr("plugin 'mls'"));
  EXPECT_THAT(m, HasSubstr("'order'"));
  EXPECT_THAT(m, HasSubstr("'9'"));
  EXPECT_THAT(m, HasSubstr("[0, 4]"));
  const std::string w = message_of<ConfigError>(
      [&] { registry.create_matcher("zncc_grad", MatcherSettings{}, {{"gradient_weight", "lots"}}); });
  EXPECT_THAT(w, HasSubstr("'gradient_weight'"));
  EXPECT_THAT(w, HasSubstr("not a number"));
}

TEST(PluginRegistry, BrokenFilesAreListedWithTheirProblem) {
  const PluginRegistry registry({kBrokenDir});
  const auto list = registry.list();
  auto problem = [&](const std::string& name) {
    const PluginInfo* i = find(list, name);
    if (!i) {
      ADD_FAILURE() << name << " not listed from " << kBrokenDir;
      return std::string();
    }
    EXPECT_EQ(i->path, kBrokenDir + "/libqdslam_plugin_" + name + ".so");
    return i->problem;
  };
  EXPECT_THAT(problem("wrong_version"),
              HasSubstr("API version " + std::to_string(kPluginApiVersion + 7) + ", this qdslam uses version " +
                        std::to_string(kPluginApiVersion)));
  EXPECT_THAT(problem("no_symbol"), HasSubstr("no entry point 'qdslam_plugin_descriptor'"));
  EXPECT_THAT(problem("null_descriptor"), HasSubstr("no descriptor"));
  EXPECT_THAT(problem("name_mismatch"), HasSubstr("'somebody_else'"));
  EXPECT_THAT(problem("bad_factory"), HasSubstr("exactly the denoiser factory"));
  EXPECT_THAT(problem("unresolved"), HasSubstr("qdslam_symbol_that_does_not_exist"));
  EXPECT_THAT(problem("garbage"), HasSubstr("cannot be loaded"));
  EXPECT_TRUE(problem("faulty").empty());  // loadable; it fails only when asked to
  // Broken files are listed after the usable ones.
  EXPECT_TRUE(list.back().problem.size() > 0);
}

TEST(PluginRegistry, AskingForABrokenPluginNamesTheFile) {
  const PluginRegistry registry({kBrokenDir});
  const std::string m = message_of<Error>([&] { registry.create_denoiser("wrong_version", DenoiserSettings{}); });
  EXPECT_THAT(m, HasSubstr(kBrokenDir + "/libqdslam_plugin_wrong_version.so"));
  EXPECT_THAT(m, HasSubstr("API version"));
  const std::string u = message_of<Error>([&] { registry.create_matcher("unresolved", MatcherSettings{}); });
  EXPECT_THAT(u, HasSubstr("libqdslam_plugin_unresolved.so"));
  EXPECT_THAT(u, HasSubstr("cannot be loaded"));
}

TEST(PluginRegistry, FailingFactoriesBecomeErrorsNamingThePlugin) {
  const PluginRegistry registry({kBrokenDir});
  const DenoiserSettings s;
  const std::string thrown = message_of<Error>([&] { registry.create_denoiser("faulty", s, {{"fail", "create"}}); });
  EXPECT_THAT(thrown, HasSubstr("plugin 'faulty'"));
  EXPECT_THAT(thrown, HasSubstr("faulty factory failed on purpose"));
  const std::string config =
      message_of<ConfigError>([&] { registry.create_denoiser("faulty", s, {{"fail", "create_config"}}); });
  EXPECT_THAT(config, HasSubstr("plugin 'faulty': faulty factory rejects its configuration"));
  const std::string null = message_of<Error>([&] { registry.create_denoiser("faulty", s, {{"fail", "null"}}); });
  EXPECT_THAT(null, HasSubstr("returned no denoiser"));
  EXPECT_NE(registry.create_denoiser("faulty", s), nullptr);
}

TEST(PluginRegistry, EarlierDirectoriesShadowLaterOnes) {
  const fs::path dir = fs::temp_directory_path() / ("qdslam_registry_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  fs::copy_file(kRealDir + "/libqdslam_plugin_fast_sor.so", dir / "libqdslam_plugin_fast_sor.so",
                fs::copy_options::overwrite_existing);
  {
    const PluginRegistry registry({dir.string(), kRealDir});
    EXPECT_EQ(registry.info("fast_sor", PluginKind::kOutlierFilter).path, (dir / "libqdslam_plugin_fast_sor.so").string());
    int listed = 0;
    for (const auto& i : registry.list()) {
      if (i.name != "fast_sor") continue;
      ++listed;
      if (i.path == kRealDir + "/libqdslam_plugin_fast_sor.so") {
        EXPECT_EQ(i.shadowed_by, (dir / "libqdslam_plugin_fast_sor.so").string());
      }
    }
    EXPECT_EQ(listed, 2);
    EXPECT_EQ(registry.search_path().front(), dir.string());
  }
  fs::remove_all(dir);
}

TEST(PluginRegistry, DefaultSearchPathStartsWithTheEnvironment) {
  ::setenv("QDSLAM_PLUGIN_PATH", "/first/dir::/second/dir", 1);
  const auto path = PluginRegistry::default_search_path();
  ::unsetenv("QDSLAM_PLUGIN_PATH");
  ASSERT_GE(path.size(), 3u);
  EXPECT_EQ(path[0], "/first/dir");
  EXPECT_EQ(path[1], "/second/dir");  // empty entries are skipped
  EXPECT_EQ(path.back(), kRealDir);   // the build tree last, so uninstalled tools work
}

TEST(PluginRegistry, MissingDirectoriesAreNotAnError) {
  const PluginRegistry registry({"/nonexistent/qdslam/plugins"});
  const auto list = registry.list();
  ASSERT_EQ(list.size(), 2u);  // the two built-ins
  EXPECT_THAT(message_of<ConfigError>([&] { registry.create_matcher("ncc", MatcherSettings{}); }),
              HasSubstr("searched /nonexistent/qdslam/plugins"));
}

TEST(PluginRegistry, RescanSeesNewFiles) {
  const fs::path dir = fs::temp_directory_path() / ("qdslam_rescan_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  PluginRegistry registry({dir.string()});
  EXPECT_THROW(registry.info("fast_mls", PluginKind::kDenoiser), ConfigError);
  fs::copy_file(kRealDir + "/libqdslam_plugin_fast_mls.so", dir / "libqdslam_plugin_fast_mls.so");
  registry.rescan();
  EXPECT_NO_THROW(registry.info("fast_mls", PluginKind::kDenoiser));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace qdslam
