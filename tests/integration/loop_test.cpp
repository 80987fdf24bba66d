// Loop closing on a real SLAM map: a synthetic sweep that returns to its start is mapped with
// loop closing off; then the part of the map made on the way back is cut loose from the start
// (its shared landmarks duplicated) and moved by a similarity, as drift would have moved it. The
// loop closer must find the start again, close the loop and bring the returning part back. The
// map merger must find the same place between two maps made of the two parts.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <map>
#include <set>

#include "core/base/error.hpp"
#include "core/geometry/alignment.hpp"
#include "core/io/frame_source.hpp"
#include "core/loop/global_ba_stage.hpp"
#include "core/loop/loop_closer.hpp"
#include "core/loop/map_merger.hpp"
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

// The keyframes' centres, by id, and how far they reach from the first.
std::map<KeyframeId, Eigen::Vector3d> centres(const Map& map) {
  std::map<KeyframeId, Eigen::Vector3d> c;
  for (const auto& [id, k] : map.keyframes()) c[id] = k.center();
  return c;
}
double extent_of(const std::map<KeyframeId, Eigen::Vector3d>& centres) {
  double extent = 0;
  for (const auto& [id, c] : centres) extent = std::max(extent, (c - centres.begin()->second).norm());
  return extent;
}

// The drift the tests give the return: 6 % in scale, 4 degrees, a few percent of the extent.
Sim3 return_drift(double extent) {
  Sim3 D;
  D.s = 1.06;
  D.R = Eigen::AngleAxisd(4.0 * M_PI / 180.0, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  D.t = Eigen::Vector3d(0.08, -0.05, 0.03) * extent;
  return D;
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
  const std::map<KeyframeId, Eigen::Vector3d> truth = centres(map);
  const double extent = extent_of(truth);
  const Sim3 D = return_drift(extent);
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

// The global BA left to the background (GlobalBaStage, as threaded runs do) ends where the one on
// the mapping thread does.
TEST_F(LoopClosing, TheGlobalBaInTheBackgroundEndsWhereTheInlineOneDoes) {
  const std::map<KeyframeId, Eigen::Vector3d> truth = centres(*map_);
  const double extent = extent_of(truth);
  const Sim3 D = return_drift(extent);
  auto close_loop = [&](Map& map, bool defer) {
    const std::set<KeyframeId> late = drift_the_return(map, 204, D);
    LoopCloser closer(LoopConfig{}, *camera_, load_shared_vocabulary(resolve_vocabulary("shipped", "test")));
    closer.set_defer_global_ba(defer);
    for (KeyframeId k : late)
      if (const LoopReport r = closer.process(map, k); r.closed) return r;
    return LoopReport{};
  };
  Map inline_map = *map_, background_map = *map_;
  const LoopReport a = close_loop(inline_map, false);
  ASSERT_TRUE(a.closed) << a.message;
  EXPECT_FALSE(a.ba_deferred);
  EXPECT_TRUE(a.ba.ok) << a.ba.message;
  const LoopReport b = close_loop(background_map, true);
  ASSERT_TRUE(b.closed) << b.message;
  EXPECT_TRUE(b.ba_deferred);
  EXPECT_FALSE(b.ba.ok) << "left to the background";
  const double graph_only = aligned_rms(background_map, truth);
  GlobalBaStage stage(*camera_, LoopConfig{}.global_ba_iterations, 0);
  stage.start(background_map);
  stage.wait();
  const std::optional<GlobalBaOutcome> r = stage.apply_finished(background_map);
  ASSERT_TRUE(r.has_value());
  ASSERT_TRUE(r->report.ok) << r->report.message;
  EXPECT_EQ(r->keyframes_corrected, background_map.keyframe_count());
  const double inline_rms = aligned_rms(inline_map, truth), background_rms = aligned_rms(background_map, truth);
  // Against the map before the drift (itself an estimate: the BA may settle elsewhere).
  Map drifted_map = *map_;
  drift_the_return(drifted_map, 204, D);
  const double drifted = aligned_rms(drifted_map, truth);
  EXPECT_LT(background_rms, 0.3 * drifted);
  EXPECT_NEAR(background_rms, inline_rms, 0.1 * inline_rms + 1e-3 * extent)
      << "inline " << inline_rms << ", background " << background_rms << ", pose graph alone " << graph_only
      << ", drifted " << drifted;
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

// A map of the source's keyframes that `keep` accepts (same ids) and the landmarks they see, moved
// by D: what tracking would have built had it started a new map there.
std::shared_ptr<Map> split_off(const Map& source, const std::function<bool(const Keyframe&)>& keep, const Sim3& D) {
  auto map = std::make_shared<Map>();
  for (const auto& [id, k] : source.keyframes())
    if (keep(k)) map->restore_keyframe(id, k.frame, D.apply(k.T_w_c));
  for (const auto& [id, lm] : source.landmarks()) {
    std::vector<std::pair<KeyframeId, int>> seen;
    for (const auto& [kf, kp] : lm.observations)
      if (map->keyframe(kf)) seen.emplace_back(kf, kp);
    if (seen.size() < 2) continue;
    map->restore_landmark(id, D * lm.p_w).reference = seen.front().first;
    for (const auto& [kf, kp] : seen) map->add_observation(id, kf, kp);
    map->update_landmark_appearance(id);
  }
  for (const auto& [id, k] : map->keyframes()) map->update_covisibility(id);
  return map;
}

TEST_F(LoopClosing, MergesTheMapOfTheSamePlaceIntoTheActiveOne) {
  // The sweep before its return is an atlas map; the return (from frame 204) is the active map,
  // in another world and scale, as a new map after a loss would be. Its first keyframes look at
  // the place the atlas map ended in.
  std::map<KeyframeId, Eigen::Vector3d> truth;
  for (const auto& [id, k] : map_->keyframes()) truth[id] = k.center();
  Sim3 D;
  D.s = 0.5;
  D.R = Eigen::AngleAxisd(30.0 * M_PI / 180.0, Eigen::Vector3d(0.2, 1.0, 0.1).normalized()).toRotationMatrix();
  D.t = Eigen::Vector3d(3.0, -1.0, 2.0);
  auto before = split_off(
      *map_, [](const Keyframe& k) { return k.frame->frame_index < 204; }, Sim3{});
  auto active = split_off(
      *map_, [](const Keyframe& k) { return k.frame->frame_index >= 204; }, D);
  ASSERT_GE(before->keyframe_count(), 20u);
  ASSERT_GE(active->keyframe_count(), 5u);
  const std::size_t total = before->keyframe_count() + active->keyframe_count();
  const std::vector<std::shared_ptr<Map>> atlas = {before};

  MapMerger merger(LoopConfig{}, *camera_, load_shared_vocabulary(resolve_vocabulary("shipped", "test")));
  EXPECT_FALSE(merger.process(*active, active->keyframes().begin()->first, {}).searched) << "no atlas, no search";
  MergeReport merged;
  for (const auto& [id, k] : std::map<KeyframeId, Keyframe>(active->keyframes())) {
    merged = merger.process(*active, id, atlas);
    if (merged.merged) break;
  }
  ASSERT_TRUE(merged.merged) << merged.message;
  EXPECT_EQ(merged.merged_map, before->id());
  EXPECT_EQ(merged.active_map, active->id());
  EXPECT_EQ(merger.maps_merged(), 1u);
  EXPECT_NEAR(merged.scale, D.s, 0.05 * D.s) << "the active map is at half the atlas map's scale";
  EXPECT_EQ(static_cast<std::size_t>(merged.keyframes_added), before->keyframe_count());
  EXPECT_GT(merged.fused, 20);
  EXPECT_EQ(active->keyframe_count(), total);

  // Where each keyframe of the atlas map went, and every keyframe against the sweep's truth.
  ASSERT_EQ(active->merges().size(), 1u);
  const MapMerge& record = active->merges().front();
  EXPECT_EQ(record.from_map, before->id());
  ASSERT_EQ(record.keyframes.size(), before->keyframe_count());
  std::map<KeyframeId, Eigen::Vector3d> truth_now;
  for (const auto& [from, to] : record.keyframes) truth_now[to] = truth.at(from);
  for (const auto& [id, c] : truth)
    if (map_->keyframe(id)->frame->frame_index >= 204) truth_now[id] = c;
  double extent = 0;
  for (const auto& [id, c] : truth) extent = std::max(extent, (c - truth.begin()->second).norm());
  const double rms = aligned_rms(*active, truth_now);
  EXPECT_LT(rms, 0.02 * extent) << "one world after the merge: rms " << rms << " of an extent " << extent;
  // The seam: the active map's keyframes share landmarks with the merged ones.
  std::set<KeyframeId> imported;
  for (const auto& [from, to] : record.keyframes) imported.insert(to);
  const std::vector<KeyframeId> neighbours = active->covisible(merged.keyframe);
  EXPECT_TRUE(std::any_of(neighbours.begin(), neighbours.end(), [&](KeyframeId n) { return imported.count(n) > 0; }))
      << "the keyframe that recognised the place is covisible with the merged map's";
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
