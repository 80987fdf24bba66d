// Loop closing on a real SLAM map: a synthetic sweep that returns to its start is mapped with
// loop closing off; then the part of the map made on the way back is cut loose from the start
// (its shared landmarks duplicated) and moved by a similarity, as drift would have moved it. The
// loop closer must find the start again, close the loop and bring the returning part back.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <map>
#include <set>

#include "core/base/error.hpp"
#include "core/geometry/alignment.hpp"
#include "core/io/frame_source.hpp"
#include "core/loop/loop_closer.hpp"
#include "core/pipeline/slam_system.hpp"
#include "integration/run_program.hpp"
#include "integration/small_sweep.hpp"

namespace qdslam {
namespace {

class LoopClosing : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    synth::SynthConfig c = testing::small_sweep(dir_->str("seq"), 240, "loop_test");
    c.events = {"loop"};
    synth::generate_sequence(c, nullptr);
    auto source = open_dataset(dir_->str("seq"));
    camera_ = new PinholeCamera(*source->calibration());
    SystemConfig config;
    config.loop.enabled = false;
    SlamSystem slam(config, *camera_, RunMode::kSequential);
    while (auto f = source->next()) slam.track(f->image, f->index, f->timestamp);
    slam.flush();
    map_ = new Map(*slam.owned_map());
  }
  static void TearDownTestSuite() {
    delete map_;
    delete camera_;
    delete dir_;
  }
  static testing::TempDir* dir_;
  static PinholeCamera* camera_;
  static Map* map_;
};
testing::TempDir* LoopClosing::dir_ = nullptr;
PinholeCamera* LoopClosing::camera_ = nullptr;
Map* LoopClosing::map_ = nullptr;

// Moves the keyframes made from frame `first_frame` on, and the landmarks only they see, by D;
// landmarks they share with earlier keyframes are split into two. Returns the moved keyframes.
std::set<KeyframeId> drift_the_return(Map& map, std::size_t first_frame, const Sim3& D) {
  std::set<KeyframeId> late;
  for (const auto& [id, k] : map.keyframes())
    if (k.frame->frame_index >= first_frame) late.insert(id);
  std::vector<LandmarkId> ids;
  for (const auto& [id, lm] : map.landmarks()) ids.push_back(id);
  for (LandmarkId l : ids) {
    const Landmark lm = *map.landmark(l);
    std::vector<std::pair<KeyframeId, int>> mine;
    bool early = false;
    for (const auto& [kf, kp] : lm.observations) {
      if (late.count(kf)) {
        mine.emplace_back(kf, kp);
      } else {
        early = true;
      }
    }
    if (mine.empty()) continue;
    if (!early) {
      map.landmark(l)->p_w = D * lm.p_w;
      continue;
    }
    const LandmarkId copy = map.add_landmark(D * lm.p_w, mine.front().first);
    for (const auto& [kf, kp] : mine) {
      map.erase_observation(l, kf);
      map.add_observation(copy, kf, kp);
    }
    map.update_landmark_appearance(copy);
    map.update_landmark_appearance(l);
  }
  for (KeyframeId id : late) map.keyframe(id)->T_w_c = D.apply(map.keyframe(id)->T_w_c);
  for (const auto& [id, k] : map.keyframes()) map.update_covisibility(id);
  return late;
}

// RMS distance of the keyframe centres to the reference ones after the best similarity.
double aligned_rms(const Map& map, const std::map<KeyframeId, Eigen::Vector3d>& reference) {
  std::vector<Eigen::Vector3d> a, b;
  for (const auto& [id, c] : reference)
    if (const Keyframe* k = map.keyframe(id)) {
      a.push_back(k->center());
      b.push_back(c);
    }
  const Sim3 S = umeyama_alignment(a, b);
  double sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) sum += (S * a[i] - b[i]).squaredNorm();
  return std::sqrt(sum / static_cast<double>(a.size()));
}

TEST_F(LoopClosing, FindsTheStartAgainAndUndoesTheDrift) {
  Map map = *map_;
  ASSERT_GE(map.keyframe_count(), 30u);
  std::map<KeyframeId, Eigen::Vector3d> truth;
  for (const auto& [id, k] : map.keyframes()) truth[id] = k.center();
  double extent = 0;
  for (const auto& [id, c] : truth) extent = std::max(extent, (c - truth.begin()->second).norm());

  Sim3 D;
  D.s = 1.06;
  D.R = Eigen::AngleAxisd(4.0 * M_PI / 180.0, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  D.t = Eigen::Vector3d(0.08, -0.05, 0.03) * extent;
  const std::set<KeyframeId> late = drift_the_return(map, 204, D);  // events.txt: loop from frame 204
  ASSERT_GE(late.size(), 5u);
  const double drifted = aligned_rms(map, truth);
  ASSERT_GT(drifted, 0.01 * extent) << "the cut must matter";

  LoopConfig config;
  LoopCloser closer(config, *camera_, load_shared_vocabulary(resolve_vocabulary("shipped", "test")));
  LoopReport closed;
  for (KeyframeId k : late) {  // the returning keyframes in order, as local mapping would hand them over
    const LoopReport r = closer.process(map, k);
    if (r.closed) {
      closed = r;
      break;
    }
  }
  ASSERT_TRUE(closed.closed) << closed.message;
  EXPECT_EQ(closer.loops_closed(), 1u);
  EXPECT_FALSE(late.count(closed.loop_keyframe)) << "the loop ends in the start of the sweep";
  EXPECT_NEAR(closed.scale, D.s, 0.03);  // the returning part is D.s times too large
  EXPECT_GE(closed.loop_matches, config.min_loop_matches);
  EXPECT_GT(closed.fused, 20);
  EXPECT_TRUE(closed.graph.ok) << closed.graph.message;
  const double after = aligned_rms(map, truth);
  EXPECT_LT(after, 0.3 * drifted) << "drifted " << drifted << ", after closing " << after;
}

TEST_F(LoopClosing, AnIntactMapHasNoLoopToClose) {
  // Tracking reconnected the returning keyframes to the start: they are covisible with it, so no
  // candidate is verified and nothing moves.
  Map map = *map_;
  LoopCloser closer(LoopConfig{}, *camera_, load_shared_vocabulary(resolve_vocabulary("shipped", "test")));
  std::map<KeyframeId, Eigen::Vector3d> before;
  for (const auto& [id, k] : map.keyframes()) before[id] = k.center();
  for (const auto& [id, k] : before) EXPECT_FALSE(closer.process(map, id).closed) << id;
  for (const auto& [id, c] : before) EXPECT_EQ((map.keyframe(id)->center() - c).norm(), 0.0);
}

TEST(LoopClosingConfig, NeedsAVocabulary) {
  const PinholeCamera camera(CameraIntrinsics{320, 240, 300, 300, 160, 120});
  EXPECT_THROW(LoopCloser(LoopConfig{}, camera, nullptr), ConfigError);
  LoopConfig off;
  off.enabled = false;
  LoopCloser closer(off, camera, nullptr);
  Map map;
  EXPECT_FALSE(closer.process(map, 0).searched);
}

}  // namespace
}  // namespace qdslam
