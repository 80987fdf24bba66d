// Hole filling: an enclosed hole in a plane or a sphere is interpolated to the surface; a hole open
// to the image border, and one across a depth step, stay open; in the voxel cloud a measured
// sample places its cell alone and cells of interpolated samples only are marked; no point is put
// on an instrument's pixels.
#include "core/dense/hole_fill.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>

#include "core/base/error.hpp"
#include "core/dense/fusion.hpp"
#include "core/geometry/camera.hpp"
#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

using DepthFn = std::function<double(const Eigen::Vector2d& xn)>;

// Measured points at every pixel where `measured(x, y)`, depth from the surface.
std::vector<ConsistentPoint> measured_points(const RayTable& rays, const DepthFn& depth,
                                             const std::function<bool(int, int)>& measured) {
  std::vector<ConsistentPoint> out;
  for (int y = 0; y < rays.height(); ++y)
    for (int x = 0; x < rays.width(); ++x) {
      if (!measured(x, y)) continue;
      ConsistentPoint p;
      p.pixel = static_cast<std::uint32_t>(y * rays.width() + x);
      p.depth = static_cast<float>(depth(rays.normalized(x, y)));
      p.score_sum = 2.0f;
      p.samples = 2;
      p.views = 2;
      out.push_back(p);
    }
  return out;
}

// A plane tilted by about 20 degrees, 100 mm in front of the camera: 1/z is affine in (x/z, y/z).
double tilted_plane(const Eigen::Vector2d& xn) { return 1.0 / (0.01 + 0.0035 * xn.x() - 0.002 * xn.y()); }

// The near side of a sphere of radius 150 mm centred 250 mm ahead.
double sphere(const Eigen::Vector2d& xn) {
  const Eigen::Vector3d d = Eigen::Vector3d(xn.x(), xn.y(), 1.0).normalized();
  const double b = 250.0 * d.z(), r = 150.0;
  const double t = b - std::sqrt(b * b - (250.0 * 250.0 - r * r));
  return t * d.z();
}

struct Fixture : ::testing::Test {
  PinholeCamera camera{test::test_intrinsics(320, 240, 300.0)};
  RayTable rays{camera};
  static bool in_disc(int x, int y, double cx, double cy, double r) { return std::hypot(x - cx, y - cy) <= r; }
};

using HoleFill = Fixture;

TEST_F(HoleFill, EnclosedHoleInAPlaneIsFilledOnThePlane) {
  const auto pts = measured_points(rays, tilted_plane, [](int x, int y) { return !in_disc(x, y, 160, 120, 30); });
  const std::vector<ConsistentPoint> filled = fill_holes(pts, rays);
  // One point per 4x4 block inside the disc (at most pi 30^2 / 16 ~ 177), none on a measured block.
  EXPECT_GT(filled.size(), 110u);
  EXPECT_LT(filled.size(), 178u);
  for (const ConsistentPoint& f : filled) {
    const int x = static_cast<int>(f.pixel % 320), y = static_cast<int>(f.pixel / 320);
    EXPECT_TRUE(in_disc(x, y, 160, 120, 31.5)) << x << "," << y;
    EXPECT_TRUE(f.interpolated());
    EXPECT_EQ(f.samples, 1);
    EXPECT_EQ(f.score_sum, 0.0f);
    EXPECT_NEAR(f.depth, tilted_plane(rays.normalized(x, y)), 1e-4 * f.depth);
  }
}

// An instrument across the hole (the keyframe's instrument mask): no point on its pixels, the
// rest of the hole filled as before; a mask of another size is refused with both sizes named.
TEST_F(HoleFill, NoPointOnAnExcludedInstrument) {
  const auto pts = measured_points(rays, tilted_plane, [](int x, int y) { return !in_disc(x, y, 160, 120, 30); });
  cv::Mat instrument(240, 320, CV_8UC1, cv::Scalar(0));
  cv::rectangle(instrument, cv::Rect(150, 0, 16, 240), cv::Scalar(255), cv::FILLED);
  const std::vector<ConsistentPoint> all = fill_holes(pts, rays), kept = fill_holes(pts, rays, {}, instrument);
  std::size_t on_it = 0;
  for (const ConsistentPoint& f : all)
    on_it += instrument.at<std::uint8_t>(static_cast<int>(f.pixel / 320), static_cast<int>(f.pixel % 320)) ? 1 : 0;
  ASSERT_GT(on_it, 10u);
  EXPECT_EQ(kept.size(), all.size() - on_it);
  for (const ConsistentPoint& f : kept)
    EXPECT_EQ(instrument.at<std::uint8_t>(static_cast<int>(f.pixel / 320), static_cast<int>(f.pixel % 320)), 0);
  try {
    fill_holes(pts, rays, {}, cv::Mat(120, 160, CV_8UC1, cv::Scalar(0)));
    ADD_FAILURE() << "a mask of another size was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("160x120"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("320x240"), std::string::npos) << e.what();
  }
}

TEST_F(HoleFill, EnclosedHoleInASphereIsFilledCloseToIt) {
  const auto pts = measured_points(rays, sphere, [](int x, int y) { return !in_disc(x, y, 120, 100, 24); });
  const std::vector<ConsistentPoint> filled = fill_holes(pts, rays);
  EXPECT_GT(filled.size(), 70u);
  double worst = 0.0;
  for (const ConsistentPoint& f : filled) {
    const double truth = sphere(rays.normalized(static_cast<int>(f.pixel % 320), static_cast<int>(f.pixel / 320)));
    worst = std::max(worst, std::abs(f.depth - truth) / truth);
  }
  EXPECT_LT(worst, 1e-3);
}

TEST_F(HoleFill, HoleOpenToTheImageBorderStaysOpen) {
  // The right 40 columns unmeasured: any fill there would be extrapolation.
  const auto pts = measured_points(rays, tilted_plane, [](int x, int) { return x < 280; });
  EXPECT_TRUE(fill_holes(pts, rays).empty());
  // The rim of the measured area (the lower half unmeasured): nothing beyond it is enclosed.
  const auto half = measured_points(rays, tilted_plane, [](int, int y) { return y < 120; });
  EXPECT_TRUE(fill_holes(half, rays).empty());
  // The same hole as in the plane test is filled once the measured area encloses it.
  const auto disc = measured_points(rays, tilted_plane, [](int x, int y) { return !in_disc(x, y, 160, 120, 30); });
  EXPECT_FALSE(fill_holes(disc, rays).empty());
}

TEST_F(HoleFill, HoleAcrossADepthStepStaysOpen) {
  // Two fronto-parallel layers (100 and 130 mm), a hole on their border.
  const auto layers = [this](const Eigen::Vector2d& xn) {
    return xn.x() < rays.normalized(160, 120).x() ? 100.0 : 130.0;
  };
  const auto pts = measured_points(rays, layers, [](int x, int y) { return !in_disc(x, y, 160, 120, 30); });
  const std::vector<ConsistentPoint> filled = fill_holes(pts, rays);
  for (const ConsistentPoint& f : filled)
    EXPECT_TRUE(std::abs(f.depth - 100.0f) < 1.0f || std::abs(f.depth - 130.0f) < 1.3f) << f.depth;
  EXPECT_LT(filled.size(), 25u) << "the disc (about 140 blocks) straddles the step";
  // Without the residual bound the fit bridges the step.
  HoleFillOptions loose;
  loose.max_residual = 1.0;
  EXPECT_GT(fill_holes(pts, rays, loose).size(), 110u);
}

TEST_F(HoleFill, NothingToFillWithoutPointsOrHoles) {
  EXPECT_TRUE(fill_holes({}, rays).empty());
  const auto full = measured_points(rays, tilted_plane, [](int, int) { return true; });
  EXPECT_TRUE(fill_holes(full, rays).empty());
}

TEST_F(HoleFill, MeasuredSamplesPlaceTheirCellAloneAndInterpolatedCellsAreMarked) {
  ConsistentPoint measured;
  measured.pixel = 120 * 320 + 160;
  measured.depth = 100.0f;
  measured.score_sum = 0.8f;
  measured.samples = 1;
  measured.views = 1;
  ConsistentPoint guess = measured;
  guess.depth = 100.05f;  // same voxel (1 mm), interpolated
  guess.score_sum = 0.0f;
  guess.views = 0;
  ConsistentPoint alone = guess;
  alone.pixel = 20 * 320 + 20;
  const std::vector<ConsistentPoint> pts = {measured, guess, alone};
  VoxelCloud v(1.0);
  v.add({pts, &rays, SE3d::Identity(), {}, {}});
  const PointCloud c = v.cloud();
  ASSERT_EQ(c.size(), 2u);
  const ScalarField* interp = c.scalar("interpolated");
  const ScalarField* support = c.scalar("support");
  const ScalarField* views = c.scalar("views");
  ASSERT_TRUE(interp && support && views);
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (std::abs(c.points[i].x()) < 1.0f) {  // the centre pixel's cell
      EXPECT_NEAR(c.points[i].z(), 100.0f, 1e-4f) << "the measured point alone places the cell";
      EXPECT_EQ(interp->values[i], 0.0f);
      EXPECT_EQ(support->values[i], 1.0f);
      EXPECT_EQ(views->values[i], 1.0f);
    } else {
      EXPECT_EQ(interp->values[i], 1.0f);
      EXPECT_EQ(support->values[i], 0.0f);
      EXPECT_EQ(views->values[i], 0.0f);
    }
  }
}

}  // namespace
}  // namespace qdslam
