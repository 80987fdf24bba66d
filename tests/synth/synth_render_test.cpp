// Rendering of the synthetic laparoscope: exact depth, consistency of poses, intrinsics and
// mesh, determinism, specular highlights, low-texture regions, visibility counts and the
// optional sensor effects.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <random>

#include "core/geometry/camera.hpp"
#include "tools/synth/camera_model.hpp"
#include "tools/synth/renderer.hpp"
#include "synth/raycast_reference.hpp"
#include "tools/synth/scene.hpp"
#include "tools/synth/texture.hpp"
#include "tools/synth/trajectory.hpp"

namespace qdslam::synth {
namespace {

struct World {
  Scene scene;
  TissueTexture texture;
  SweepTrajectory sweep;
  Trajectory poses;
  double exposure;
  explicit World(std::uint64_t seed)
      : scene([&] {
          SceneOptions o;
          o.seed = seed;
          return o;
        }()),
        texture(scene, seed, 0.2),
        sweep(scene, seed, 299 / 30.0),
        poses(sweep.sample(300, 30.0)),
        exposure(Renderer::auto_exposure(scene, poses)) {}
};

const World& world() {
  static const World w(1);
  return w;
}

RenderOptions quiet(const World& w, int supersample = 2) {
  RenderOptions o;
  o.noise_sigma = 0.0;
  o.exposure = w.exposure;
  o.supersample = supersample;
  return o;
}

using testing::brute_force_raycast;

// Checks depth(u, v) against an independent ray cast along the calibration's ray of (u, v).
void expect_depth_exact(const World& w, const CameraIntrinsics& K, const cv::Mat& depth, const SE3d& T) {
  const PinholeCamera cam(K);
  int surface = 0;
  for (int j = 0; j < 6; ++j) {
    for (int i = 0; i < 6; ++i) {
      const int u = 7 + i * (K.width - 14) / 5, v = 5 + j * (K.height - 10) / 5;
      const auto ray = cam.unproject({u, v});
      ASSERT_TRUE(ray.has_value());
      const Eigen::Vector3d d = T.linear() * *ray;  // z component 1 in the camera: t is depth
      const auto t = brute_force_raycast(w.scene.mesh(), T.translation(), d);
      const float z = depth.at<float>(v, u);
      if (!t) {
        EXPECT_EQ(z, 0.0f) << "pixel " << u << "," << v;
        continue;
      }
      ++surface;
      EXPECT_NEAR(z, *t, 0.05) << "pixel " << u << "," << v;
    }
  }
  EXPECT_GT(surface, 30);
}

TEST(SynthRender, DepthIsTheRayCastDistanceToTheMesh) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  Renderer r(w.scene, w.texture, K, quiet(w));
  const SE3d& T = w.poses[100].T_w_c;
  const cv::Mat depth = r.depth(T);
  ASSERT_EQ(depth.type(), CV_32F);
  expect_depth_exact(w, K, depth, T);
}

TEST(SynthRender, DistortedDepthFollowsTheCalibrationRays) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 75.0, {-0.30, 0.10, 0.001, -0.0005, -0.015});
  Renderer r(w.scene, w.texture, K, quiet(w));
  const SE3d& T = w.poses[40].T_w_c;
  expect_depth_exact(w, K, r.depth(T), T);
  // Barrel distortion: the image must not be a plain pinhole render.
  Renderer pinhole(w.scene, w.texture, make_intrinsics(160, 120, 75.0), quiet(w));
  cv::Mat diff;
  cv::absdiff(r.render(T, 0), pinhole.render(T, 0), diff);
  EXPECT_GT(cv::mean(diff)[1], 2.0);
}

TEST(SynthRender, MeshPointsProjectWhereTheDepthSays) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  Renderer r(w.scene, w.texture, K, quiet(w));
  const PinholeCamera cam(K);
  for (int frame : {0, 150, 299}) {
    const SE3d& T = w.poses[static_cast<std::size_t>(frame)].T_w_c;
    const cv::Mat depth = r.depth(T);
    std::vector<std::uint32_t> views(w.scene.mesh().vertices.size(), 0);
    r.add_views(T, views);
    const SE3d T_c_w = T.inverse();
    int checked = 0, agree = 0;
    for (std::size_t v = 0; v < views.size(); v += 37) {
      if (views[v] == 0) continue;
      const Eigen::Vector3d p = T_c_w * w.scene.mesh().vertices[v];
      const auto px = cam.project(p);
      ASSERT_TRUE(px.has_value());
      const int u0 = static_cast<int>(std::floor(px->x())), v0 = static_cast<int>(std::floor(px->y()));
      if (u0 < 0 || v0 < 0 || u0 + 1 >= K.width || v0 + 1 >= K.height) continue;
      float lo = 1e9f, hi = -1e9f;
      for (int dv = 0; dv <= 1; ++dv)
        for (int du = 0; du <= 1; ++du) {
          const float z = depth.at<float>(v0 + dv, u0 + du);
          lo = std::min(lo, z);
          hi = std::max(hi, z);
        }
      ++checked;
      if (lo > 0.0f && p.z() >= lo - 0.05 && p.z() <= hi + 0.05) ++agree;
    }
    EXPECT_GT(checked, 200) << "frame " << frame;
    EXPECT_GE(agree, checked * 97 / 100) << "frame " << frame;
  }
}

TEST(SynthRender, DeterministicPerSeedAndFrame) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  RenderOptions o = quiet(w);
  o.noise_sigma = 2.0;
  Renderer a(w.scene, w.texture, K, o), b(w.scene, w.texture, K, o);
  const SE3d& T = w.poses[77].T_w_c;
  const cv::Mat first = a.render(T, 77);
  EXPECT_EQ(cv::norm(first, a.render(T, 77), cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(first, b.render(T, 77), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(first, b.render(T, 78), cv::NORM_L1), 0.0);  // fresh sensor noise per frame

  static const World other(2);
  RenderOptions o2 = o;
  o2.seed = 2;
  Renderer c(other.scene, other.texture, K, o2);
  cv::Mat diff;
  cv::absdiff(first, c.render(other.poses[77].T_w_c, 77), diff);
  EXPECT_GT(cv::mean(diff)[2], 5.0);
}

TEST(SynthRender, WetHighlightsExistAndMoveWithTheCamera) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  Renderer r(w.scene, w.texture, K, quiet(w));
  struct Spot {
    int frame;
    int count;
    Eigen::Vector2d centroid;
  };
  std::vector<Spot> spots;
  for (int f = 0; f < 300; f += 20) {
    const cv::Mat img = r.render(w.poses[static_cast<std::size_t>(f)].T_w_c, 0);
    Spot s{f, 0, Eigen::Vector2d::Zero()};
    for (int v = 0; v < img.rows; ++v)
      for (int u = 0; u < img.cols; ++u) {
        const cv::Vec3b p = img.at<cv::Vec3b>(v, u);
        // Near-white: highlights are the light's colour, tissue never is.
        if (std::min({p[0], p[1], p[2]}) >= 225) {
          ++s.count;
          s.centroid += Eigen::Vector2d(u, v);
        }
      }
    if (s.count > 0) s.centroid /= s.count;
    spots.push_back(s);
  }
  int with_highlights = 0;
  for (const auto& s : spots) with_highlights += s.count >= 3 ? 1 : 0;
  EXPECT_GE(with_highlights, 8) << "of " << spots.size() << " frames";
  double max_shift = 0.0;
  for (std::size_t i = 1; i < spots.size(); ++i)
    if (spots[i].count >= 3 && spots[i - 1].count >= 3)
      max_shift = std::max(max_shift, (spots[i].centroid - spots[i - 1].centroid).norm());
  EXPECT_GT(max_shift, 5.0);
}

TEST(SynthRender, LowTextureRegionsAreFlatAndVesselsAreNot) {
  const World& w = world();
  EXPECT_GE(w.texture.smooth_fraction(), 0.2);
  EXPECT_LE(w.texture.smooth_fraction(), 0.45);
  const CameraIntrinsics K = make_intrinsics(320, 240, 70.0);
  Renderer r(w.scene, w.texture, K, quiet(w));
  const PinholeCamera cam(K);
  long surface = 0, flat = 0;
  std::vector<double> smooth_sd, vessel_sd;
  for (int frame : {30, 120, 230}) {
    const SE3d& T = w.poses[static_cast<std::size_t>(frame)].T_w_c;
    // Local texture energy: the spread of the image minus its low-pass, over 7 x 7 pixels,
    // so that smooth shading gradients (which give no features to track) do not count.
    cv::Mat grey, g32, low, detail, mean, sq;
    cv::cvtColor(r.render(T, 0), grey, cv::COLOR_BGR2GRAY);
    grey.convertTo(g32, CV_32F);
    cv::GaussianBlur(g32, low, {0, 0}, 2.0);
    detail = g32 - low;
    cv::blur(detail, mean, {7, 7});
    cv::blur(detail.mul(detail), sq, {7, 7});
    const cv::Mat depth = r.depth(T);
    for (int v = 4; v < K.height - 4; v += 2) {
      for (int u = 4; u < K.width - 4; u += 2) {
        const float z = depth.at<float>(v, u);
        if (z <= 0.0f) continue;
        const float m = mean.at<float>(v, u);
        const double sd = std::sqrt(std::max(0.0f, sq.at<float>(v, u) - m * m));
        ++surface;
        if (sd < 1.0) ++flat;
        const Eigen::Vector3d p = T * (z * *cam.unproject({u, v}));
        if (w.texture.smooth_weight(p.x(), p.y()) > 0.9f) smooth_sd.push_back(sd);
        if (w.texture.vessel_weight(p.x(), p.y()) > 0.6f) vessel_sd.push_back(sd);
      }
    }
  }
  ASSERT_GT(surface, 10000);
  EXPECT_GT(static_cast<double>(flat) / surface, 0.15) << "low-variance fraction of the image";
  ASSERT_GT(smooth_sd.size(), 500u);
  ASSERT_GT(vessel_sd.size(), 100u);
  // Medians: a highlight sliding over a smooth region is contrast too, but rare.
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double smooth_median = median(smooth_sd), vessel_median = median(vessel_sd);
  EXPECT_LT(smooth_median, 1.0);
  EXPECT_GT(vessel_median, 3.0);
  EXPECT_GT(vessel_median, 4.0 * smooth_median);
}

TEST(SynthRender, ViewsCountVisibleVerticesOnly) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  Renderer r(w.scene, w.texture, K, quiet(w));
  const PinholeCamera cam(K);
  const SE3d& T = w.poses[200].T_w_c;
  std::vector<std::uint32_t> views(w.scene.mesh().vertices.size(), 0);
  r.add_views(T, views);
  r.add_views(T, views);
  const cv::Mat depth = r.depth(T);
  const SE3d T_c_w = T.inverse();
  long seen = 0, hidden_in_image = 0, hidden_and_occluded = 0;
  for (std::size_t v = 0; v < views.size(); ++v) {
    ASSERT_TRUE(views[v] == 0 || views[v] == 2);
    const Eigen::Vector3d p = T_c_w * w.scene.mesh().vertices[v];
    const auto px = cam.project(p);
    const bool inside = px && cam.in_image(*px);
    if (views[v] > 0) {
      ++seen;
      ASSERT_TRUE(inside) << "vertex " << v << " counted but outside the image";
      continue;
    }
    if (!inside) continue;
    const Eigen::Vector3d to_cam = T.translation() - w.scene.mesh().vertices[v];
    if (w.scene.mesh().normals[v].cast<double>().dot(to_cam) <= 0.0) continue;  // back-facing
    ++hidden_in_image;
    const int u = static_cast<int>(std::lround(px->x())), vv = static_cast<int>(std::lround(px->y()));
    const float z = depth.at<float>(std::clamp(vv, 0, K.height - 1), std::clamp(u, 0, K.width - 1));
    if (z > 0.0f && z < p.z() - 0.3) ++hidden_and_occluded;
  }
  EXPECT_GT(seen, 10000);
  // Front-facing vertices in the image that were not counted are behind other tissue.
  EXPECT_GE(hidden_and_occluded, hidden_in_image * 9 / 10) << hidden_in_image;
}

TEST(SynthRender, SensorEffects) {
  const World& w = world();
  const CameraIntrinsics K = make_intrinsics(160, 120, 70.0);
  const SE3d& T = w.poses[120].T_w_c;
  RenderOptions o = quiet(w);
  o.circular_fov = true;
  const cv::Mat circ = Renderer(w.scene, w.texture, K, o).render(T, 0);
  EXPECT_EQ(circ.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(circ.at<cv::Vec3b>(119, 159), cv::Vec3b(0, 0, 0));
  EXPECT_GT(circ.at<cv::Vec3b>(60, 80)[2], 40);

  o.circular_fov = false;
  const cv::Mat vig = Renderer(w.scene, w.texture, K, o).render(T, 0);
  o.vignetting = false;
  const cv::Mat flat = Renderer(w.scene, w.texture, K, o).render(T, 0);
  const cv::Rect centre(60, 45, 40, 30), corner(0, 0, 30, 20);
  const double ratio_vig = cv::mean(vig(corner))[2] / cv::mean(vig(centre))[2];
  const double ratio_flat = cv::mean(flat(corner))[2] / cv::mean(flat(centre))[2];
  EXPECT_LT(ratio_vig, 0.9 * ratio_flat);

  // Motion blur along the sweep lowers the image's high-frequency energy.
  std::vector<SE3d> sub;
  for (int s = 0; s < 5; ++s) sub.push_back(w.sweep.pose_at(w.poses[120].timestamp + (s - 2) * 0.012));
  Renderer rb(w.scene, w.texture, K, quiet(w));
  auto sharpness = [](const cv::Mat& img) {
    cv::Mat g, lap;
    cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    cv::Laplacian(g, lap, CV_32F);
    return cv::mean(cv::abs(lap))[0];
  };
  const cv::Mat sharp = rb.render(T, 0), blurred = rb.render(sub, 0);
  EXPECT_LT(sharpness(blurred), 0.85 * sharpness(sharp));
  cv::Mat diff;
  cv::absdiff(sharp, blurred, diff);
  EXPECT_LT(cv::mean(diff)[2], 20.0);  // same view, just smeared

  // Supersampling changes edges and highlights, not the picture.
  cv::absdiff(sharp, Renderer(w.scene, w.texture, K, quiet(w, 1)).render(T, 0), diff);
  EXPECT_LT(cv::mean(diff)[2], 3.0);

  // Sensor noise has the requested spread.
  RenderOptions noisy = quiet(w);
  noisy.noise_sigma = 4.0;
  cv::Mat a, b, d;
  Renderer(w.scene, w.texture, K, noisy).render(T, 5).convertTo(a, CV_32F);
  sharp.convertTo(b, CV_32F);
  cv::Scalar mu, sd;
  cv::meanStdDev(a(centre) - b(centre), mu, sd);
  EXPECT_NEAR(sd[1], 4.0, 0.6);
}

}  // namespace
}  // namespace qdslam::synth
