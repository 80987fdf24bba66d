// SystemConfig: Table I defaults, the shipped config files, printing round trip.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/pipeline/system_config.hpp"

namespace qdslam {
namespace {

TEST(SystemConfig, DefaultsAreThePapersTableI) {
  const SystemConfig c;
  EXPECT_DOUBLE_EQ(c.densify.alpha_min, 0.05);
  EXPECT_DOUBLE_EQ(c.densify.alpha_max, 0.09);
  EXPECT_EQ(c.densify.window, 19);
  EXPECT_DOUBLE_EQ(c.densify.tau, 0.3);
  EXPECT_DOUBLE_EQ(c.densify.parallax_min_deg, 2.14);
  EXPECT_DOUBLE_EQ(c.densify.parallax_max_deg, 90.0);
  EXPECT_DOUBLE_EQ(c.densify.beta, 1.5);
  EXPECT_DOUBLE_EQ(c.postprocess.rho, 4.0);
  EXPECT_EQ(c.postprocess.kappa, 40);
  EXPECT_EQ(c.postprocess.eta, 40);
  EXPECT_EQ(c.features.pyramid_levels, 8);
  EXPECT_DOUBLE_EQ(c.features.scale_factor, 1.2);
  EXPECT_NO_THROW(validate_config(c));
}

TEST(SystemConfig, PrintParsesBackToSameValues) {
  SystemConfig c;
  c.densify.tau = 0.55;
  c.preprocess.monochrome = "bgr_gray";
  const SystemConfig back = parse_system_config(print_system_config(c));
  EXPECT_DOUBLE_EQ(back.densify.tau, 0.55);
  EXPECT_EQ(back.preprocess.monochrome, "bgr_gray");
}

TEST(SystemConfig, EvenWindowRejected) {
  EXPECT_THROW(parse_system_config("densify: {window: 18}"), ConfigError);
}

TEST(SystemConfig, InvertedAlphaRangeRejected) {
  try {
    parse_system_config("densify: {alpha_min: 0.2, alpha_max: 0.1}", "x.yaml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("alpha_min"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("x.yaml"), std::string::npos);
  }
}

TEST(SystemConfig, ShippedConfigsLoad) {
  const std::filesystem::path dir = std::filesystem::path(QDSLAM_SOURCE_DIR) / "config";
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.path().extension() != ".yaml") continue;
    // Server configs (a top-level `source` section, SLAM settings under `slam`) are checked by tests/server.
    if (YAML::LoadFile(e.path().string())["source"]) continue;
    SCOPED_TRACE(e.path().string());
    EXPECT_NO_THROW(load_system_config(e.path().string()));
    ++n;
  }
  EXPECT_GE(n, 1);
}

}  // namespace
}  // namespace qdslam

namespace qdslam {
namespace {

// config/default.yaml documents the defaults; it must stay in step with the structs.
TEST(SystemConfig, ShippedDefaultFileEqualsBuiltInDefaults) {
  const std::string path = std::string(QDSLAM_SOURCE_DIR) + "/config/default.yaml";
  EXPECT_EQ(print_system_config(load_system_config(path)), print_system_config(SystemConfig{}))
      << "regenerate with: qdslam-config > config/default.yaml";
  // Every key is listed (not just left to its default): the file is the documentation.
  std::ifstream in(path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string printed = print_system_config(SystemConfig{});
  EXPECT_EQ(text.substr(text.find('\n')), printed.substr(printed.find('\n')))
      << "regenerate with: qdslam-config > config/default.yaml";
}

}  // namespace
}  // namespace qdslam
