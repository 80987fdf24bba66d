// Synthetic scene geometry, camera model and exploration sweep: analytic gradients, exact ray
// casting, distortion round trips against qdslam::PinholeCamera, and the sweep's distances.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "core/geometry/camera.hpp"
#include "tools/synth/camera_model.hpp"
#include "synth/raycast_reference.hpp"
#include "tools/synth/scene.hpp"
#include "tools/synth/trajectory.hpp"

namespace qdslam::synth {
namespace {

const Scene& scene() {
  static const Scene s([] {
    SceneOptions o;
    o.seed = 1;
    return o;
  }());
  return s;
}

using testing::brute_force_raycast;

TEST(SynthScene, GradientMatchesFiniteDifferences) {
  const Scene& s = scene();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(s.x_min() + 1, s.x_max() - 1), uy(s.y_min() + 1, s.y_max() - 1);
  for (int k = 0; k < 200; ++k) {
    const double x = ux(rng), y = uy(rng), h = 1e-4;
    const Eigen::Vector2d g = s.gradient(x, y);
    const double gx = (s.height(x + h, y) - s.height(x - h, y)) / (2 * h);
    const double gy = (s.height(x, y + h) - s.height(x, y - h)) / (2 * h);
    EXPECT_NEAR(g.x(), gx, 1e-5 * (1 + std::abs(gx))) << x << "," << y;
    EXPECT_NEAR(g.y(), gy, 1e-5 * (1 + std::abs(gy))) << x << "," << y;
  }
}

TEST(SynthScene, MeshSamplesTheHeightfieldAndFacesPointUp) {
  const Scene& s = scene();
  const TriangleMesh& m = s.mesh();
  ASSERT_EQ(m.vertices.size(), static_cast<std::size_t>(s.grid_nx()) * static_cast<std::size_t>(s.grid_ny()));
  ASSERT_EQ(m.normals.size(), m.vertices.size());
  EXPECT_EQ(m.faces.size(), 2u * static_cast<std::size_t>(s.grid_nx() - 1) * static_cast<std::size_t>(s.grid_ny() - 1));
  for (std::size_t v = 0; v < m.vertices.size(); v += 997) {
    EXPECT_NEAR(m.vertices[v].z(), s.height(m.vertices[v].x(), m.vertices[v].y()), 1e-12);
    EXPECT_NEAR(m.normals[v].norm(), 1.0f, 1e-5f);
  }
  for (std::size_t f = 0; f < m.faces.size(); f += 101) {
    const auto& F = m.faces[f];
    const Eigen::Vector3d n = (m.vertices[static_cast<std::size_t>(F[1])] - m.vertices[static_cast<std::size_t>(F[0])])
                                  .cross(m.vertices[static_cast<std::size_t>(F[2])] - m.vertices[static_cast<std::size_t>(F[0])]);
    EXPECT_GT(n.z(), 0.0) << "face " << f << " is not counter-clockwise seen from above";
  }
  // Organ-like relief with an enclosing wall, not a flat plane.
  double lo = 1e9, hi = -1e9;
  for (double x = -70; x <= 70; x += 5)
    for (double y = -55; y <= 55; y += 5) {
      lo = std::min(lo, s.height(x, y));
      hi = std::max(hi, s.height(x, y));
    }
  EXPECT_GT(hi - lo, 20.0);  // lobes of centimetres over the floor
  EXPECT_GT(s.height(s.x_max(), 0.0), hi + 10.0);
  EXPECT_GT(s.height(0.0, s.y_min()), hi + 10.0);
}

TEST(SynthScene, RaycastMatchesBruteForce) {
  const Scene& s = scene();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int hits = 0;
  for (int k = 0; k < 12; ++k) {
    const Eigen::Vector3d o(40 * u(rng), 30 * u(rng), 120 + 20 * u(rng));
    const Eigen::Vector3d d(0.5 * u(rng), 0.5 * u(rng), -1.0);
    const auto a = s.raycast(o, d);
    const auto b = brute_force_raycast(s.mesh(), o, d);
    ASSERT_EQ(a.has_value(), b.has_value());
    if (a) {
      EXPECT_NEAR(*a, *b, 1e-9);
      ++hits;
    }
  }
  EXPECT_EQ(hits, 12);
  // Rays that leave the scene sideways or upwards miss.
  EXPECT_FALSE(s.raycast({0, 0, 150}, {0, 0, 1}).has_value());
  EXPECT_FALSE(s.raycast({500, 0, 150}, {1, 0, -0.1}).has_value());
}

TEST(SynthScene, SeedChangesTheScene) {
  SceneOptions o;
  o.seed = 2;
  o.spacing_mm = 2.0;
  const Scene other(o);
  EXPECT_GT(std::abs(other.height(-40, 30) - scene().height(-40, 30)) + std::abs(other.height(30, -40) - scene().height(30, -40)),
            0.1);
  o.seed = 1;
  const Scene same(o);
  EXPECT_EQ(same.height(12.3, -4.5), scene().height(12.3, -4.5));
}

TEST(SynthCamera, DistortionRoundTripAndMatchesPinholeCamera) {
  const Distortion k{-0.28, 0.09, 0.0007, -0.0004, -0.012};
  const CameraIntrinsics K = make_intrinsics(640, 480, 70.0, k);
  EXPECT_NEAR(2.0 * std::atan(0.5 * 640 / K.fx) * 180.0 / M_PI, 70.0, 1e-9);
  EXPECT_NEAR(K.cx, 319.5, 3.0);
  EXPECT_NEAR(K.cy, 239.5, 3.0);
  const PinholeCamera cam(K);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.6, 0.6);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector2d xn(u(rng), 0.75 * u(rng));
    const auto back = undistort_normalized(k, distort_normalized(k, xn));
    ASSERT_TRUE(back.has_value());
    EXPECT_LT((*back - xn).norm(), 1e-10);
    const Eigen::Vector3d p(xn.x() * 80.0, xn.y() * 80.0, 80.0);
    const auto ours = project_point(K, p);
    const auto theirs = cam.project(p);
    ASSERT_TRUE(ours && theirs);
    EXPECT_LT((*ours - *theirs).norm(), 1e-9);
  }
  // Numeric Jacobian.
  const Eigen::Vector2d x0(0.3, -0.2);
  const Eigen::Matrix2d J = distort_normalized_jacobian(k, x0);
  for (int c = 0; c < 2; ++c) {
    Eigen::Vector2d h = Eigen::Vector2d::Zero();
    h[c] = 1e-6;
    const Eigen::Vector2d num = (distort_normalized(k, x0 + h) - distort_normalized(k, x0 - h)) / 2e-6;
    EXPECT_LT((num - J.col(c)).norm(), 1e-7);
  }
}

TEST(SynthTrajectory, SweepStaysAtLaparoscopicDistancesAndKeepsMoving) {
  const Scene& s = scene();
  const double fps = 30.0;
  const int frames = 300;
  const SweepTrajectory sweep(s, 1, (frames - 1) / fps);
  const Trajectory poses = sweep.sample(frames, fps);
  ASSERT_EQ(poses.size(), static_cast<std::size_t>(frames));
  const auto& V = s.mesh().vertices;
  double path = 0.0;
  for (int i = 0; i < frames; ++i) {
    const SE3d& T = poses[static_cast<std::size_t>(i)].T_w_c;
    EXPECT_NEAR(poses[static_cast<std::size_t>(i)].timestamp, i / fps, 1e-12);
    EXPECT_LT((T.linear().transpose() * T.linear() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_NEAR(T.linear().determinant(), 1.0, 1e-12);
    const Eigen::Vector3d c = T.translation();
    // Along the optical axis: the tissue in the middle of the image.
    const auto axis = s.raycast(c, T.linear().col(2));
    ASSERT_TRUE(axis.has_value()) << "frame " << i << " does not look at tissue";
    EXPECT_GE(*axis, 55.0) << "frame " << i;
    EXPECT_LE(*axis, 155.0) << "frame " << i;
    if (i % 10 == 0) {
      double nearest = std::numeric_limits<double>::infinity();
      for (std::size_t v = 0; v < V.size(); v += 3) nearest = std::min(nearest, (V[v] - c).norm());
      EXPECT_GE(nearest, 40.0) << "frame " << i;
      EXPECT_LE(nearest, 200.0) << "frame " << i;
    }
    if (i > 0) {
      const SE3d& P = poses[static_cast<std::size_t>(i - 1)].T_w_c;
      const double step = (c - P.translation()).norm();
      path += step;
      // Never a rotation in place: at least 3 mm/s of translation in every frame interval.
      EXPECT_GT(step, 3.0 / fps) << "frame " << i;
      // Smooth: no jumps (hand-held laparoscope, < 100 mm/s, < 30 deg/s).
      EXPECT_LT(step, 100.0 / fps) << "frame " << i;
      const double angle = Eigen::AngleAxisd(P.linear().transpose() * T.linear()).angle();
      EXPECT_LT(angle, (30.0 / fps) * M_PI / 180.0) << "frame " << i;
    }
  }
  EXPECT_GT(path, 100.0);  // a real sweep over the organs
  const SE3d& a = poses.front().T_w_c;
  const SE3d& b = poses.back().T_w_c;
  EXPECT_GT((a.translation() - b.translation()).head<2>().norm(), 60.0);
  EXPECT_GT(Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle(), 5.0 * M_PI / 180.0);

  // Deterministic per seed, different across seeds.
  const SweepTrajectory again(s, 1, (frames - 1) / fps), other(s, 2, (frames - 1) / fps);
  EXPECT_EQ(again.pose_at(3.3).matrix(), sweep.pose_at(3.3).matrix());
  EXPECT_GT((other.pose_at(3.3).translation() - sweep.pose_at(3.3).translation()).norm(), 0.1);
}

}  // namespace
}  // namespace qdslam::synth
