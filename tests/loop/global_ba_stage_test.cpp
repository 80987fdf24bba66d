// The background global BA on a scene with known truth: the map's perturbed keyframes and points
// come back to the noise level; a keyframe and a landmark added while it ran follow their parent
// and reference keyframe rigidly; a newer start, an abort or another map's result is never applied.
#include "core/loop/global_ba_stage.hpp"

#include <gtest/gtest.h>

#include "mapping/ba_test_scene.hpp"

namespace qdslam {
namespace {

using namespace ba_test;

constexpr int kIterations = 20;

TEST(GlobalBaStage, CorrectsTheMapAndCarriesWhatWasAddedMeanwhile) {
  const Scene s = arc_scene(400, 0.5, 0.0, 11);
  Built b;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 12);
  const Errors before = aligned_errors(b, s);
  const PinholeCamera camera(intrinsics());
  GlobalBaStage stage(camera, kIterations, 0);
  stage.start(b.map);
  EXPECT_TRUE(stage.pending());
  // Meanwhile local mapping adds a keyframe (a child of keyframe 5) and a landmark it created.
  SE3d rel = SE3d::Identity();
  rel.translation() = Eigen::Vector3d(0.2, 0.0, 0.1);
  const KeyframeId k6 = b.map.add_keyframe(std::make_shared<FrameData>(), b.map.keyframe(5)->T_w_c * rel);
  b.map.keyframe(k6)->parent = 5;
  const Eigen::Vector3d in_k6(0.1, -0.2, 5.0);
  const LandmarkId l6 = b.map.add_landmark(b.map.keyframe(k6)->T_w_c * in_k6, k6);
  stage.wait();
  const std::optional<GlobalBaOutcome> r = stage.apply_finished(b.map);
  ASSERT_TRUE(r.has_value());
  EXPECT_TRUE(r->report.ok) << r->report.message;
  EXPECT_FALSE(stage.pending());
  EXPECT_EQ(r->keyframes_corrected, 6u);
  EXPECT_EQ(r->keyframes_followed, 1u);
  EXPECT_EQ(r->landmarks_followed, 1u);
  EXPECT_EQ(r->landmarks_corrected, b.map.landmark_count() - 1);
  EXPECT_LT(r->report.final_rms_px, 0.75);
  const Errors after = aligned_errors(b, s);
  EXPECT_LT(after.max_centre, 0.3 * before.max_centre);
  EXPECT_LT(after.median_point, 0.3 * before.median_point);
  EXPECT_LT(after.max_centre, 0.02);
  // The added keyframe kept its pose relative to its parent, the landmark its place in it.
  const SE3d rel_after = b.map.keyframe(5)->T_w_c.inverse() * b.map.keyframe(k6)->T_w_c;
  EXPECT_TRUE(rel_after.isApprox(rel, 1e-9));
  EXPECT_LT((b.map.keyframe(k6)->T_w_c.inverse() * b.map.landmark(l6)->p_w - in_k6).norm(), 1e-9);
  // Nothing more to apply.
  EXPECT_FALSE(stage.apply_finished(b.map).has_value());
  const GlobalBaStats st = stage.stats();
  EXPECT_EQ(st.started, 1u);
  EXPECT_EQ(st.applied, 1u);
  EXPECT_EQ(st.aborted, 0u);
  EXPECT_GT(st.cpu_ms, 0.0);
}

TEST(GlobalBaStage, AbortedSupersededOrForeignResultsAreNotApplied) {
  const Scene s = arc_scene(300, 0.5, 0.0, 21);
  Built b, other;
  build_map(b, s, {1, 2, 3, 4, 5}, true, 22);
  build_map(other, s, {1, 2, 3, 4, 5}, true, 23);
  const PinholeCamera camera(intrinsics());
  GlobalBaStage stage(camera, kIterations, 0);
  auto poses = [](const Map& m) {
    std::vector<SE3d> v;
    for (const auto& [id, kf] : m.keyframes()) v.push_back(kf.T_w_c);
    return v;
  };
  const std::vector<SE3d> untouched = poses(b.map);
  // Aborted (a reset): dropped.
  stage.start(b.map);
  stage.drop();
  stage.wait();
  EXPECT_FALSE(stage.pending());
  EXPECT_FALSE(stage.apply_finished(b.map).has_value());
  for (std::size_t i = 0; i < untouched.size(); ++i) EXPECT_TRUE(poses(b.map)[i].isApprox(untouched[i], 0.0)) << i;
  // Another map's result is not applied to this one, and waits for its own.
  stage.start(other.map);
  stage.wait();
  EXPECT_FALSE(stage.apply_finished(b.map).has_value());
  EXPECT_TRUE(stage.pending());
  EXPECT_TRUE(stage.apply_finished(other.map).has_value());
  // Two starts in a row: the first is superseded, only the second applies.
  stage.start(b.map);
  stage.start(b.map);
  stage.wait();
  EXPECT_TRUE(stage.apply_finished(b.map).has_value());
  EXPECT_FALSE(stage.apply_finished(b.map).has_value());
  const GlobalBaStats st = stage.stats();
  EXPECT_EQ(st.started, 4u);
  EXPECT_EQ(st.applied, 2u);
  EXPECT_EQ(st.aborted, 2u);
}

}  // namespace
}  // namespace qdslam
