// Cloud-to-mesh evaluation: known offsets, ICP recovery, coverage, min_views, bad input.
#include "core/eval/cloud_eval.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <random>

#include "core/base/error.hpp"
#include "core/eval/mesh_distance.hpp"
#include "core/io/ply.hpp"
#include "test_shapes.hpp"

namespace qdslam {
namespace {

CloudEvalOptions no_alignment() {
  CloudEvalOptions o;
  o.alignment = CloudAlignment::kNone;
  o.coverage_samples = 20000;
  return o;
}

TEST(CloudEval, PlaneOffsetAlongNormalsGivesExactDistance) {
  const TriangleMesh plane = test::flat_plane(20.0, 40);
  std::vector<Eigen::Vector3d> pts;
  int sign = 1;
  for (const auto& s : test::sample_surface(plane, 5000, 1)) {
    pts.push_back(s.point + sign * 0.5 * s.normal);
    sign = -sign;
  }
  const CloudEvalResult r = evaluate_cloud(test::to_cloud(pts), plane, no_alignment());
  EXPECT_EQ(r.distance.count, 5000u);
  EXPECT_NEAR(r.distance.rmse, 0.5, 1e-3);
  EXPECT_NEAR(r.distance.max, 0.5, 1e-3);
  EXPECT_NEAR(r.distance.min, 0.5, 1e-3);
  EXPECT_NEAR(r.p85, 0.5, 1e-3);
  EXPECT_NEAR(r.mesh_bbox_diagonal, 20.0 * std::sqrt(2.0), 1e-9);
  EXPECT_NEAR(r.threshold, 0.2 * std::sqrt(2.0), 1e-9);  // 1 % of the diagonal: 0.28 < 0.5
  EXPECT_EQ(r.fraction_within, 0.0);
  CloudEvalOptions loose = no_alignment();
  loose.threshold = 0.6;
  EXPECT_EQ(evaluate_cloud(test::to_cloud(pts), plane, loose).fraction_within, 1.0);
}

TEST(CloudEval, SphereOffsetOutwardGivesExactDistance) {
  const TriangleMesh sphere = test::icosphere(30.0, 4);
  std::vector<Eigen::Vector3d> pts;
  for (const auto& s : test::sample_surface(sphere, 20000, 2)) pts.push_back(s.point + 0.5 * s.normal);
  const CloudEvalResult r = evaluate_cloud(test::to_cloud(pts), sphere, no_alignment());
  EXPECT_NEAR(r.distance.rmse, 0.5, 1e-3);
  EXPECT_NEAR(r.distance.median, 0.5, 1e-3);
  EXPECT_NEAR(r.distance.max, 0.5, 1e-3);
  EXPECT_NEAR(r.rmse_below_p85, 0.5, 1e-3);
}

TEST(CloudEval, IcpRecoversAKnownSmallSim3) {
  const TriangleMesh mesh = test::bumpy_surface(40.0, 80);
  const Sim3 truth = test::make_sim3(1.03, {0.3, -0.5, 1.0}, 2.0 * M_PI / 180.0, {0.6, -0.4, 0.3});
  // Keep the cloud off the border so that every point has its true partner inside the mesh.
  std::vector<Eigen::Vector3d> pts;
  const Sim3 inv = truth.inverse();
  for (const auto& s : test::sample_surface(mesh, 30000, 3))
    if (s.point.x() > 4 && s.point.x() < 36 && s.point.y() > 4 && s.point.y() < 36) pts.push_back(inv * s.point);
  CloudEvalOptions o;
  o.coverage_samples = 20000;
  const CloudEvalResult before = evaluate_cloud(test::to_cloud(pts), mesh, no_alignment());
  const CloudEvalResult r = evaluate_cloud(test::to_cloud(pts), mesh, o);
  ASSERT_TRUE(r.icp.has_value());
  EXPECT_GT(before.distance.rmse, 0.1);
  EXPECT_LT(r.distance.rmse, 1e-3);
  EXPECT_NEAR(r.transform.s, truth.s, 1e-5);
  EXPECT_LT((r.transform.t - truth.t).norm(), 1e-3);
  EXPECT_LT((r.transform.R - truth.R).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_GE(r.icp->rms_history.size(), 2u);
  EXPECT_LT(r.icp->rms_history.back(), r.icp->rms_history.front());
}

TEST(CloudEval, IcpStartsFromTheGivenInitialTransform) {
  const TriangleMesh mesh = test::bumpy_surface(40.0, 60);
  const Sim3 truth = test::make_sim3(0.5, {1.0, 0.2, 0.1}, 0.8, {5.0, -3.0, 2.0});  // far from identity
  std::vector<Eigen::Vector3d> pts;
  for (const auto& s : test::sample_surface(mesh, 20000, 4))
    if (s.point.x() > 4 && s.point.x() < 36 && s.point.y() > 4 && s.point.y() < 36)
      pts.push_back(truth.inverse() * s.point);
  CloudEvalOptions o;
  o.coverage_samples = 20000;
  o.initial = test::make_sim3(0.49, {1.0, 0.25, 0.1}, 0.79, {5.1, -3.0, 2.1});
  o.icp.max_iterations = 100;
  const CloudEvalResult r = evaluate_cloud(test::to_cloud(pts), mesh, o);
  EXPECT_LT(r.distance.rmse, 1e-3);
  EXPECT_NEAR(r.transform.s, 0.5, 1e-4);
  EXPECT_NEAR(r.initial.s, 0.49, 1e-12);
}

TEST(CloudEval, CoverageOfAHalfSampledPlane) {
  const TriangleMesh plane = test::flat_plane(20.0, 20);
  std::vector<Eigen::Vector3d> pts;
  for (int j = 0; j <= 200; ++j)
    for (int i = 0; i <= 100; ++i) pts.emplace_back(0.1 * i, 0.1 * j, 0.0);  // x in [0, 10]
  CoverageOptions c;
  c.distance = 0.2;
  const CoverageResult r = surface_coverage(plane, pts, c);
  EXPECT_EQ(r.samples, 200000u);
  EXPECT_NEAR(r.total_area, 400.0, 1e-9);
  EXPECT_NEAR(r.eligible_area, 400.0, 1e-9);
  // Half the plane plus the band of width < d beyond x = 10.
  EXPECT_GT(r.fraction, 0.5 - 0.005);
  EXPECT_LT(r.fraction, 0.5 + 0.2 / 20.0 + 0.005);
  // Deterministic: the same inputs give the same samples.
  EXPECT_EQ(surface_coverage(plane, pts, c).covered, r.covered);
  // A point set far away covers nothing.
  std::vector<Eigen::Vector3d> far = pts;
  for (auto& p : far) p.z() += 1.0;
  EXPECT_EQ(surface_coverage(plane, far, c).covered, 0u);
}

TEST(CloudEval, CoverageRestrictedToWellSeenTriangles) {
  TriangleMesh plane = test::flat_plane(20.0, 20);
  ScalarField views{"views", {}};
  for (const auto& v : plane.vertices) views.values.push_back(v.x() <= 10.0 ? 5.0f : 1.0f);
  plane.scalars.push_back(views);
  std::vector<Eigen::Vector3d> seen_half;
  for (int j = 0; j <= 200; ++j)
    for (int i = 0; i <= 100; ++i) seen_half.emplace_back(0.1 * i, 0.1 * j, 0.0);
  CoverageOptions c;
  c.distance = 0.2;
  c.min_views = 3;
  const CoverageResult r = surface_coverage(plane, seen_half, c);
  EXPECT_EQ(r.eligible_triangles, 400u);  // 10 of 20 columns of cells, 20 rows, two triangles each
  EXPECT_NEAR(r.eligible_area, 200.0, 1e-9);
  EXPECT_GT(r.fraction, 0.999);
  c.min_views = 6;
  EXPECT_THROW(surface_coverage(plane, seen_half, c), InputError);
  plane.scalars.clear();
  c.min_views = 1;
  EXPECT_THROW(surface_coverage(plane, seen_half, c), InputError);
}

// The breathing wall of the clinical preset: the half of the plane with x > 10 moves, and the cloud
// holds it displaced; the static-only evaluation judges the half that held still.
TEST(CloudEval, StaticSurfaceOnlyLeavesTheMovingPartOut) {
  TriangleMesh plane = test::flat_plane(20.0, 20);
  ScalarField motion{kSurfaceMotionField, {}};
  for (const auto& v : plane.vertices) motion.values.push_back(v.x() <= 10.0 ? 0.0f : 1.5f);
  plane.scalars.push_back(motion);
  std::vector<Eigen::Vector3d> pts;
  for (int j = 0; j <= 200; ++j)
    for (int i = 0; i <= 200; ++i) {
      const double x = 0.1 * i;
      if (x > 9.85 && x < 10.15) continue;                  // a point on the boundary belongs to either side
      pts.emplace_back(x, 0.1 * j, x < 10.0 ? 0.05 : 1.0);  // the moving half 1.0 off
    }
  CloudEvalOptions o = no_alignment();
  o.coverage_distance = 0.2;
  const CloudEvalResult all = evaluate_cloud(test::to_cloud(pts), plane, o);
  EXPECT_GT(all.distance.rmse, 0.5);
  EXPECT_EQ(all.moving_points, 0u);
  o.max_surface_motion = 0.01;
  const CloudEvalResult still = evaluate_cloud(test::to_cloud(pts), plane, o);
  EXPECT_NEAR(still.distance.rmse, 0.05, 1e-6);
  EXPECT_EQ(still.distances.size() + still.moving_points, pts.size());
  EXPECT_EQ(still.source_index.size(), still.distances.size());
  EXPECT_NEAR(static_cast<double>(still.moving_points), 0.5 * static_cast<double>(pts.size()),
              0.02 * static_cast<double>(pts.size()));
  for (std::size_t k = 0; k < still.source_index.size(); ++k) EXPECT_LT(pts[still.source_index[k]].x(), 10.0);
  // Coverage over the static half, which the cloud covers (the moving half is 1.0 off: not covered).
  EXPECT_NEAR(still.coverage.eligible_area, 200.0, 1e-9);
  EXPECT_GT(still.coverage.fraction, 0.98);
  EXPECT_LT(all.coverage.fraction, 0.52);
  nlohmann::json j = still;
  EXPECT_EQ(j["cloud"]["moving_points"].get<std::size_t>(), still.moving_points);
  EXPECT_EQ(j["options"]["max_surface_motion"].get<double>(), 0.01);

  // Everything on the moving half, or no motion field at all: named errors.
  std::vector<Eigen::Vector3d> moving;
  for (const auto& p : pts)
    if (p.x() > 10.0) moving.push_back(p);
  try {
    evaluate_cloud(test::to_cloud(moving), plane, o);
    ADD_FAILURE() << "no error for a cloud that is all on moving surface";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("max_surface_motion"), std::string::npos) << e.what();
  }
  plane.scalars.clear();
  try {
    evaluate_cloud(test::to_cloud(pts), plane, o);
    ADD_FAILURE() << "no error for a mesh without the motion field";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(kSurfaceMotionField), std::string::npos) << e.what();
  }
}

TEST(CloudEval, ViewsSurviveThePlyFilesTheGeneratorWrites) {
  TriangleMesh plane = test::flat_plane(20.0, 20);
  ScalarField views{"views", {}};
  for (const auto& v : plane.vertices) views.values.push_back(v.x() <= 10.0 ? 5.0f : 0.0f);
  plane.scalars.push_back(views);
  const auto dir = std::filesystem::temp_directory_path();
  const std::string mesh_path = (dir / "qdslam_eval_views_mesh.ply").string();
  const std::string cloud_path = (dir / "qdslam_eval_views_cloud.ply").string();
  write_ply(mesh_path, plane);
  std::vector<Eigen::Vector3d> pts;
  for (int j = 0; j <= 100; ++j)
    for (int i = 0; i <= 50; ++i) pts.emplace_back(0.2 * i, 0.2 * j, 0.05);
  write_ply(cloud_path, test::to_cloud(pts));
  CloudEvalOptions o = no_alignment();
  o.min_views = 1;
  o.coverage_distance = 0.4;
  const CloudEvalResult r = evaluate_cloud(read_ply_cloud(cloud_path), read_ply_mesh(mesh_path), o);
  EXPECT_NEAR(r.coverage.eligible_area, 200.0, 1e-6);
  EXPECT_GT(r.coverage.fraction, 0.999);
  EXPECT_NEAR(r.distance.rmse, 0.05, 1e-6);
}

TEST(CloudEval, EmptyCloudIsAnInputError) {
  const TriangleMesh plane = test::flat_plane(1.0, 1);
  try {
    evaluate_cloud(PointCloud{}, plane);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "cloud is empty");
  }
  PointCloud all_nan;
  all_nan.points.assign(3, Eigen::Vector3f::Constant(std::nanf("")));
  EXPECT_THROW(evaluate_cloud(all_nan, plane), InputError);
  PointCloud one;
  one.points.emplace_back(0.5f, 0.5f, 0.1f);
  EXPECT_THROW(evaluate_cloud(one, TriangleMesh{}, no_alignment()), InputError);
}

TEST(CloudEval, NonFinitePointsAreDroppedAndCounted) {
  const TriangleMesh plane = test::flat_plane(10.0, 10);
  PointCloud cloud;
  for (int i = 0; i < 100; ++i) cloud.points.emplace_back(0.1f * static_cast<float>(i), 5.0f, 0.25f);
  cloud.points[10].y() = std::nanf("");
  cloud.points[20].z() = std::numeric_limits<float>::infinity();
  const CloudEvalResult r = evaluate_cloud(cloud, plane, no_alignment());
  EXPECT_EQ(r.input_points, 100u);
  EXPECT_EQ(r.dropped_non_finite, 2u);
  EXPECT_EQ(r.distance.count, 98u);
  EXPECT_EQ(r.source_index[10], 11u);
  EXPECT_NEAR(r.distance.rmse, 0.25, 1e-6);
}

TEST(CloudEval, JsonCarriesTheSummary) {
  const TriangleMesh plane = test::flat_plane(10.0, 10);
  PointCloud cloud;
  for (int i = 0; i < 50; ++i)
    cloud.points.emplace_back(0.2f * static_cast<float>(i), 0.1f * static_cast<float>(i), 0.0f);
  const nlohmann::json j = evaluate_cloud(cloud, plane, no_alignment());
  EXPECT_EQ(j.at("cloud").at("evaluated_points").get<int>(), 50);
  EXPECT_EQ(j.at("alignment").at("method").get<std::string>(), "none");
  EXPECT_TRUE(j.at("alignment").at("icp").is_null());
  EXPECT_TRUE(j.at("coverage").contains("fraction"));
  EXPECT_TRUE(j.contains("p85"));
  EXPECT_THROW(parse_cloud_alignment("rigid"), ConfigError);
}

}  // namespace
}  // namespace qdslam
