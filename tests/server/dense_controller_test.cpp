// server::DenseController: the thread-safe wrapper of qdslam::DenseStage — what SIGHUP reload applies
// now, what waits for the next reset, and that a bad plugin leaves the old settings in place.
#include "server/pipeline/dense_controller.hpp"

#include <gtest/gtest.h>

#include "core/base/error.hpp"
#include "core/dense/plugin_registry.hpp"

namespace qdslam::server {
namespace {

PinholeCamera test_camera() {
  CameraIntrinsics k;
  k.width = 320;
  k.height = 240;
  k.fx = k.fy = 300.0;
  k.cx = 160.0;
  k.cy = 120.0;
  return PinholeCamera(k);
}

DenseSettings base_config() {
  DenseSettings c;
  c.postprocess.outlier_filter = "none";
  c.postprocess.denoiser = "none";
  return c;
}

TEST(DenseController, ReloadSwitchesPluginsNowAndTheRestAtTheNextReset) {
  DenseController stage(base_config(), test_camera(), PluginRegistry::instance());
  EXPECT_EQ(stage.reload(base_config()), "densification unchanged");

  DenseSettings fresh = base_config();
  fresh.postprocess.denoiser = "fast_mls";
  const std::string msg = stage.reload(fresh);
  EXPECT_NE(msg.find("denoiser 'fast_mls'"), std::string::npos) << msg;
  EXPECT_EQ(stage.denoiser(), "fast_mls");

  fresh.postprocess.kappa = 12;
  EXPECT_NE(stage.reload(fresh).find("at the next reset"), std::string::npos);
  stage.reset();  // builds a fresh stage from the reloaded config: must not throw
  EXPECT_EQ(stage.denoiser(), "fast_mls");
  EXPECT_EQ(stage.final_cloud(), nullptr);
}

TEST(DenseController, UnknownPluginOnReloadThrowsAndKeepsTheOldOne) {
  DenseController stage(base_config(), test_camera(), PluginRegistry::instance());
  DenseSettings bad = base_config();
  bad.postprocess.denoiser = "no_such_denoiser";
  EXPECT_THROW(stage.reload(bad), ConfigError);
  EXPECT_EQ(stage.denoiser(), "none");
  EXPECT_THROW(stage.set_matcher("no_such_matcher"), ConfigError);
  EXPECT_EQ(stage.matcher(), base_config().densify.matcher);
}

TEST(DenseController, FinishWithoutKeyframesGivesAnEmptyCloud) {
  DenseController stage(base_config(), test_camera(), PluginRegistry::instance());
  const DenseResult r = stage.finish();
  ASSERT_NE(r.cloud, nullptr);
  EXPECT_TRUE(r.cloud->empty());
  EXPECT_EQ(stage.final_cloud(), r.cloud);
  stage.reset();
  EXPECT_EQ(stage.final_cloud(), nullptr);
}

}  // namespace
}  // namespace qdslam::server
