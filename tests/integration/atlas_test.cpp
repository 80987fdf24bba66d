// The atlas end to end: a synthetic sweep whose scope is pulled out for 4 s while the camera moves
// on, then returns to where the sweep began. Tracking must leave the lost map for a new one, the
// merger must bring the first map back into it when the camera returns, and the trajectory must be
// one trajectory again. With new maps off, the same sweep has no pose after the blackout unless
// it relocalises.
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>

#include "core/eval/trajectory_eval.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/tum.hpp"
#include "core/pipeline/refined_trajectory.hpp"
#include "core/pipeline/slam_system.hpp"
#include "integration/run_program.hpp"
#include "integration/small_sweep.hpp"
#include "tools/synth/sequence.hpp"

namespace qdslam {
namespace {

struct AtlasRun {
  std::vector<std::string> reasons;
  std::size_t maps = 0, atlas = 0;
  std::vector<MergeReport> merges;
  MapSnapshotPtr final_map;
  Trajectory trajectory, groundtruth;
  std::size_t tracked_all = 0;
};

class Atlas : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    synth::SynthConfig c = testing::small_sweep(dir_->str("seq"), 480, "atlas_test");
    c.seed = 2;  // the blackout (frames 140-259) ends over tissue the first map never saw
    c.events = {"blackout", "loop"};
    c.blackout_seconds = 4.0;
    synth::generate_sequence(c, nullptr);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  // threaded: local mapping, loop closing and merging on their own thread, as a free-running
  // replay (SlamSystem::set_replay), which must give the sequential mode's result.
  // live: threaded as a live camera runs (no replay: the global BA after a merge runs in the
  // background), each frame still waiting until mapping has handled what it sent, so that the
  // test does not depend on the machine's speed.
  static AtlasRun run(const SystemConfig& config, bool threaded = false, bool live = false,
                      GlobalBaStats* global_ba = nullptr) {
    auto source = open_dataset(dir_->str("seq"));
    const PinholeCamera camera(*source->calibration());
    SlamSystem slam(config, camera, threaded ? RunMode::kThreaded : RunMode::kSequential);
    slam.set_replay(threaded && !live);
    RefinedTrajectory poses;
    AtlasRun r;
    while (auto f = source->next()) {
      const TrackingOutput out = slam.track(f->image, f->index, f->timestamp);
      if (live)
        while (slam.mapping_stage().in_flight() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      if (out.state_changed) r.reasons.push_back(std::to_string(out.frame_index) + ": " + out.reason);
      poses.add(out);
      if (f->T_w_c_gt) r.groundtruth.push_back({f->timestamp, *f->T_w_c_gt});
    }
    slam.flush();
    r.maps = slam.maps_started();
    r.atlas = slam.atlas_maps();
    r.merges = slam.merges();
    EXPECT_EQ(slam.maps_merged(), r.merges.size());  // the count the server's status reads
    EXPECT_EQ(slam.loops_closed(), slam.loops().size());
    r.final_map = slam.final_snapshot();
    r.trajectory = poses.compose(r.final_map);
    r.tracked_all = poses.size();
    if (global_ba) *global_ba = slam.global_ba_stats();
    return r;
  }
  // The run with the defaults, made once for the suite.
  static const AtlasRun& defaults() {
    static const AtlasRun r = run(SystemConfig{});
    return r;
  }
  static testing::TempDir* dir_;
};
testing::TempDir* Atlas::dir_ = nullptr;

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}

TEST_F(Atlas, ANewMapAfterTheBlackoutIsMergedWithTheFirstWhenTheCameraReturns) {
  const AtlasRun& r = defaults();
  ASSERT_EQ(r.maps, 2u) << join(r.reasons);
  ASSERT_EQ(r.merges.size(), 1u) << join(r.reasons);
  EXPECT_EQ(r.atlas, 0u) << "the first map left the atlas when it was merged";
  const MergeReport& m = r.merges.front();
  EXPECT_GT(m.frame_index, 259u) << "recognised after the blackout";
  EXPECT_LT(m.match_frame_index, 140u) << "at a place of the first map";
  EXPECT_GE(m.place_matches, LoopConfig{}.min_loop_matches);
  // One map holds both parts of the sweep.
  bool before = false, after = false;
  for (const auto& [id, kf] : r.final_map->keyframes) {
    before = before || kf.frame->frame_index < 140;
    after = after || kf.frame->frame_index > 259;
  }
  EXPECT_TRUE(before && after);
  ASSERT_NE(r.final_map->merges, nullptr);
  EXPECT_EQ(r.final_map->merges->size(), 1u);
  // The frames of both maps in one trajectory, in one world.
  EXPECT_EQ(r.trajectory.size(), r.tracked_all) << "every live pose is in the final map";
  EXPECT_GE(r.trajectory.size(), 300u) << join(r.reasons);
  const auto ate = evaluate_trajectory(r.trajectory, r.groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 1.0) << "ATE " << ate.ate_rmse_percent << " % of the path";
}

// Threaded as live: the merge's global BA runs in the background while mapping goes on, and is
// applied (flush() waits for it); one map and a trajectory as accurate as the sequential run's.
TEST_F(Atlas, ALiveRunLeavesTheMergesGlobalBaToTheBackground) {
  GlobalBaStats g;
  const AtlasRun r = run(SystemConfig{}, true, true, &g);
  ASSERT_EQ(r.merges.size(), 1u) << join(r.reasons);
  EXPECT_TRUE(r.merges.front().ba_deferred);
  EXPECT_GE(g.started, 1u);
  EXPECT_GE(g.applied, 1u);
  EXPECT_EQ(g.started, g.applied + g.aborted + g.failed) << "nothing left pending after flush()";
  EXPECT_GT(g.cpu_ms, 0.0);
  EXPECT_EQ(r.trajectory.size(), r.tracked_all) << "every live pose is in the final map";
  const auto ate = evaluate_trajectory(r.trajectory, r.groundtruth);
  const auto sequential = evaluate_trajectory(defaults().trajectory, defaults().groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 1.0) << "ATE " << ate.ate_rmse_percent << " % of the path";
  EXPECT_LT(ate.ate_rmse_percent, 2.0 * sequential.ate_rmse_percent + 0.05)
      << "live " << ate.ate_rmse_percent << " %, sequential " << sequential.ate_rmse_percent << " %";
}

TEST_F(Atlas, WithoutNewMapsTrackingWaitsForRelocalisation) {
  SystemConfig config;
  config.tracking.new_map_after_s = -1;
  const AtlasRun r = run(config);
  EXPECT_EQ(r.maps, 1u) << join(r.reasons);
  EXPECT_TRUE(r.merges.empty());
  // Lost from the blackout until the camera is back over the first map: far fewer poses.
  EXPECT_LT(r.trajectory.size() + 50, defaults().trajectory.size()) << join(r.reasons);
}

TEST_F(Atlas, AThreadedReplayStartsAndMergesTheSameMaps) {
  const AtlasRun r = run(SystemConfig{}, true);
  const AtlasRun& sequential = defaults();
  ASSERT_EQ(r.maps, sequential.maps) << join(r.reasons);
  ASSERT_EQ(r.merges.size(), sequential.merges.size()) << join(r.reasons);
  EXPECT_EQ(r.merges.front().frame_index, sequential.merges.front().frame_index);
  ASSERT_EQ(r.trajectory.size(), sequential.trajectory.size());
  for (std::size_t i = 0; i < r.trajectory.size(); ++i)
    EXPECT_TRUE(r.trajectory[i].T_w_c.isApprox(sequential.trajectory[i].T_w_c, 1e-9)) << "frame " << i;
}

}  // namespace
}  // namespace qdslam
