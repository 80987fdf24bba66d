// Free-form key -> value maps in config structs (per-plugin parameters): reading, printing,
// round trip, and the errors for malformed maps.
#include <gtest/gtest.h>

#include "core/base/config.hpp"

namespace qdslam {
namespace {

struct WithParams {
  std::string plugin = "mls";
  StringMap params;
  int count = 2;
  template <class V>
  void visit(V& v) {
    v("plugin", plugin, "plugin name");
    v("params", params, "plugin parameters");
    v("count", count, "a count", in_range(1, 5));
  }
};

struct Outer {
  WithParams stage;
  template <class V>
  void visit(V& v) {
    v.section("stage", stage);
  }
};

std::string message_of(const std::string& yaml) {
  try {
    config_from_yaml<Outer>(YAML::Load(yaml), "p.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return {};
}

TEST(ConfigParams, AbsentMapStaysEmpty) {
  const Outer o = config_from_yaml<Outer>(YAML::Load("stage: {plugin: sor}"));
  EXPECT_TRUE(o.stage.params.empty());
  EXPECT_EQ(o.stage.plugin, "sor");
}

TEST(ConfigParams, ScalarsOfAnyTypeAreReadAsText) {
  const Outer o = config_from_yaml<Outer>(
      YAML::Load("stage:\n  params:\n    radius: 0.5\n    order: 2\n    polynomial: true\n    mode: fast\n"));
  ASSERT_EQ(o.stage.params.size(), 4u);
  EXPECT_EQ(o.stage.params.at("radius"), "0.5");
  EXPECT_EQ(o.stage.params.at("order"), "2");
  EXPECT_EQ(o.stage.params.at("polynomial"), "true");
  EXPECT_EQ(o.stage.params.at("mode"), "fast");
}

TEST(ConfigParams, AnyKeyIsAcceptedInsideTheMap) {
  // The consumer (the plugin registry) knows which keys a plugin takes; the config layer does not.
  const Outer o = config_from_yaml<Outer>(YAML::Load("stage: {params: {whatever_key: 1}}"));
  EXPECT_EQ(o.stage.params.count("whatever_key"), 1u);
}

TEST(ConfigParams, UnknownKeysBesideTheMapAreStillRejected) {
  const std::string m = message_of("stage: {params: {a: 1}, cuont: 3}");
  EXPECT_NE(m.find("'stage.cuont'"), std::string::npos) << m;
  EXPECT_NE(m.find("params"), std::string::npos) << m;  // listed among the allowed keys
}

TEST(ConfigParams, NonMappingIsAnErrorNamingTheKey) {
  const std::string m = message_of("stage: {params: 5}");
  EXPECT_NE(m.find("'stage.params'"), std::string::npos) << m;
  EXPECT_NE(m.find("mapping"), std::string::npos) << m;
  EXPECT_NE(m.find("p.yaml"), std::string::npos) << m;
}

TEST(ConfigParams, NonScalarValueIsAnErrorNamingTheFullKey) {
  const std::string m = message_of("stage: {params: {radius: [1, 2]}}");
  EXPECT_NE(m.find("'stage.params.radius'"), std::string::npos) << m;
  EXPECT_NE(m.find("scalar"), std::string::npos) << m;
}

TEST(ConfigParams, NullMeansEmpty) {
  const Outer o = config_from_yaml<Outer>(YAML::Load("stage:\n  params:\n"));
  EXPECT_TRUE(o.stage.params.empty());
}

TEST(ConfigParams, EmptyMapPrintsAsBraces) {
  const std::string text = config_to_yaml(Outer{});
  EXPECT_NE(text.find("params: {}"), std::string::npos) << text;
  const Outer back = config_from_yaml<Outer>(YAML::Load(text));
  EXPECT_TRUE(back.stage.params.empty());
}

TEST(ConfigParams, PrintedMapLoadsBackEqual) {
  Outer o;
  o.stage.params = {{"radius", "1e-3"}, {"order", "2"}, {"flag", "yes"}, {"text", "a: b"}};
  const std::string text = config_to_yaml(o);
  const Outer back = config_from_yaml<Outer>(YAML::Load(text));
  EXPECT_EQ(back.stage.params, o.stage.params) << text;
  EXPECT_EQ(back.stage.count, 2);
  EXPECT_NE(text.find("plugin parameters"), std::string::npos) << text;  // doc printed as a comment
}

TEST(ConfigParams, ValidatorAcceptsAnyMap) {
  Outer o;
  o.stage.params = {{"", ""}, {"k", "not checked here"}};
  EXPECT_NO_THROW(validate_config(o));
  o.stage.count = 9;
  EXPECT_THROW(validate_config(o), ConfigError);  // the other fields are still checked
}

}  // namespace
}  // namespace qdslam
