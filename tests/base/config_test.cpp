// The generic config visitors: defaults, parsing, unknown keys, ranges, printing round trip.
#include <gtest/gtest.h>

#include "core/base/config.hpp"

namespace qdslam {
namespace {

struct Inner {
  int count = 3;
  template <class V>
  void visit(V& v) {
    v("count", count, "a count", in_range(1, 10));
  }
};

struct Outer {
  double tau = 0.3;
  bool flag = false;
  std::string mode = "a";
  Inner inner;
  template <class V>
  void visit(V& v) {
    v("tau", tau, "threshold", in_range(-1.0, 1.0));
    v("flag", flag, "a flag");
    v("mode", mode, "mode", OneOf{"a", "b"});
    v.section("inner", inner);
  }
  void check() const {
    if (flag && mode == "b") throw ConfigError("flag and mode b exclude each other");
  }
};

std::string message_of(const std::string& yaml) {
  try {
    config_from_yaml<Outer>(YAML::Load(yaml), "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return {};
}

TEST(Config, EmptyDocumentGivesDefaults) {
  const Outer o = config_from_yaml<Outer>(YAML::Load(""));
  EXPECT_DOUBLE_EQ(o.tau, 0.3);
  EXPECT_FALSE(o.flag);
  EXPECT_EQ(o.mode, "a");
  EXPECT_EQ(o.inner.count, 3);
}

TEST(Config, ValuesAreRead) {
  const Outer o = config_from_yaml<Outer>(YAML::Load("tau: 0.5\nflag: true\nmode: a\ninner: {count: 7}"));
  EXPECT_DOUBLE_EQ(o.tau, 0.5);
  EXPECT_TRUE(o.flag);
  EXPECT_EQ(o.inner.count, 7);
}

TEST(Config, UnknownKeyNamesKeyAndFile) {
  const std::string m = message_of("tau: 0.5\ntua: 1");
  EXPECT_NE(m.find("test.yaml"), std::string::npos) << m;
  EXPECT_NE(m.find("unknown config key 'tua'"), std::string::npos) << m;
  EXPECT_NE(m.find("tau"), std::string::npos) << m;  // lists what is allowed
}

TEST(Config, UnknownNestedKeyHasFullPath) {
  const std::string m = message_of("inner: {cuont: 2}");
  EXPECT_NE(m.find("'inner.cuont'"), std::string::npos) << m;
}

TEST(Config, OutOfRangeNamesKeyValueAndRange) {
  const std::string m = message_of("inner: {count: 11}");
  EXPECT_NE(m.find("'inner.count'"), std::string::npos) << m;
  EXPECT_NE(m.find("11"), std::string::npos) << m;
  EXPECT_NE(m.find("[1, 10]"), std::string::npos) << m;
}

TEST(Config, WrongTypeIsAnError) {
  const std::string m = message_of("tau: high");
  EXPECT_NE(m.find("'tau'"), std::string::npos) << m;
  EXPECT_NE(m.find("'high'"), std::string::npos) << m;
  EXPECT_NE(m.find("number"), std::string::npos) << m;
}

TEST(Config, NanIsOutOfRange) {
  EXPECT_NE(message_of("tau: .nan").find("'tau'"), std::string::npos);
}

TEST(Config, EnumValueOutsideSet) {
  const std::string m = message_of("mode: c");
  EXPECT_NE(m.find("one of {a, b}"), std::string::npos) << m;
}

TEST(Config, CrossFieldCheckRuns) {
  EXPECT_NE(message_of("flag: true\nmode: b").find("exclude"), std::string::npos);
}

TEST(Config, SectionMustBeMapping) {
  EXPECT_NE(message_of("inner: 5").find("mapping"), std::string::npos);
}

TEST(Config, PrintedConfigLoadsBackEqual) {
  Outer o;
  o.tau = -0.25;
  o.mode = "b";
  o.inner.count = 9;
  const std::string text = config_to_yaml(o);
  const Outer back = config_from_yaml<Outer>(YAML::Load(text));
  EXPECT_DOUBLE_EQ(back.tau, -0.25);
  EXPECT_EQ(back.mode, "b");
  EXPECT_EQ(back.inner.count, 9);
  EXPECT_NE(text.find("threshold"), std::string::npos);  // docs are printed as comments
}

TEST(Config, ValidatorCatchesValuesSetInCode) {
  Outer o;
  o.inner.count = 0;
  EXPECT_THROW(validate_config(o), ConfigError);
  o.inner.count = 1;
  EXPECT_NO_THROW(validate_config(o));
}

TEST(Config, MissingFileIsNamed) {
  try {
    load_config_file<Outer>("/nonexistent/qdslam.yaml");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/qdslam.yaml"), std::string::npos);
  }
}

}  // namespace
}  // namespace qdslam
