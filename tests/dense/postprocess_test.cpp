// PostProcessor with the real plugins on a noisy plane with planted outliers: SOR removes the
// outliers, MLS reduces the noise, the fast plugins agree with PCL's, "none" is the identity, the
// graph is shared and restricted correctly, and failing plugins give Errors with the input intact.
// TiledPostProcessor: close to the whole-cloud run, the same result whether the input arrived in
// one update or several, only changed tiles redone, interruptible, bad tile sizes refused.
#include "core/dense/postprocess.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <map>
#include <random>

#include "core/base/error.hpp"
#include "core/dense/knn.hpp"

namespace qdslam {
namespace {

using ::testing::HasSubstr;

const std::string kRealDir = std::string(QDSLAM_BINARY_DIR) + "/plugins";
const std::string kBrokenDir = std::string(QDSLAM_BINARY_DIR) + "/tests/dense_plugins";

// The plane n . x = d with n = (0.2, 0.1, 1) / |.|, d = 50 mm (a tilted surface ~50 mm away).
const Eigen::Vector3f kNormal = Eigen::Vector3f(0.2f, 0.1f, 1.0f).normalized();
constexpr float kOffset = 50.0f;
constexpr float kSigma = 0.2f;  // noise along the normal (mm)

float plane_distance(const Eigen::Vector3f& p) { return kNormal.dot(p) - kOffset; }

// `inliers` noisy points on the plane over 60 x 60 mm, then `outliers` points 4..12 mm off it.
// Scalar "planted" is 1 for the outliers; colours are the point index, to check they travel along.
PointCloud noisy_plane(int inliers, int outliers, unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 60.0f), off(4.0f, 12.0f), sign(-1.0f, 1.0f);
  std::normal_distribution<float> noise(0.0f, kSigma);
  PointCloud c;
  ScalarField planted{"planted", {}};
  for (int i = 0; i < inliers + outliers; ++i) {
    const float x = u(rng), y = u(rng);
    const float z = (kOffset - kNormal.x() * x - kNormal.y() * y) / kNormal.z();
    const float h = i < inliers ? noise(rng) : (sign(rng) < 0 ? -1.0f : 1.0f) * off(rng);
    c.points.push_back(Eigen::Vector3f(x, y, z) + h * kNormal);
    c.colors.push_back({static_cast<std::uint8_t>(i & 255), static_cast<std::uint8_t>((i >> 8) & 255), 0});
    planted.values.push_back(i < inliers ? 0.0f : 1.0f);
  }
  c.scalars.push_back(planted);
  return c;
}

double rmse_to_plane(const PointCloud& c) {
  double s = 0.0;
  for (const auto& p : c.points) s += static_cast<double>(plane_distance(p)) * plane_distance(p);
  return std::sqrt(s / static_cast<double>(c.size()));
}

PostprocessConfig config(const std::string& filter, const std::string& denoiser) {
  PostprocessConfig c;
  c.outlier_filter = filter;
  c.denoiser = denoiser;
  return c;
}

PluginRegistry& registry() {
  static PluginRegistry r({kRealDir, kBrokenDir});
  return r;
}

TEST(PostProcess, OutlierFiltersRemoveThePlantedOutliers) {
  const PointCloud in = noisy_plane(12000, 60);
  for (const std::string filter : {"sor", "fast_sor"}) {
    PostprocessStats stats;
    const PointCloud out = PostProcessor(config(filter, "none"), registry()).process(in, &stats);
    const ScalarField* planted = out.scalar("planted");
    ASSERT_NE(planted, nullptr) << filter;
    int outliers_left = 0;
    for (float v : planted->values) outliers_left += v > 0.5f;
    EXPECT_EQ(outliers_left, 0) << filter;
    EXPECT_GE(out.size(), 12000u * 99 / 100) << filter;  // inliers kept
    EXPECT_EQ(stats.input_points, in.size());
    EXPECT_EQ(stats.outliers_removed, in.size() - out.size());
    EXPECT_EQ(stats.output_points, out.size());
    EXPECT_EQ(stats.outlier_filter, filter);
    EXPECT_EQ(out.colors.size(), out.size());
  }
}

TEST(PostProcess, FastSorGivesTheSameMaskAsPcl) {
  const PointCloud in = noisy_plane(8000, 40, 2);
  for (const auto& [kappa, rho] : {std::pair{40, 4.0}, std::pair{10, 1.0}, std::pair{5, 0.2}}) {
    const OutlierFilterSettings s{kappa, rho};
    const auto pcl = registry().create_outlier_filter("sor", s);
    const auto fast = registry().create_outlier_filter("fast_sor", s);
    const std::vector<std::uint8_t> a = pcl->keep_mask(in, nullptr);
    const NeighbourGraph graph = compute_knn_graph(in, kappa + 3);  // a longer graph than needed is fine
    const std::vector<std::uint8_t> b = fast->keep_mask(in, &graph);
    const std::vector<std::uint8_t> c = fast->keep_mask(in, nullptr);  // searches itself
    ASSERT_EQ(a.size(), in.size());
    int differ = 0, removed = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      differ += a[i] != b[i];
      removed += a[i] == 0;
    }
    EXPECT_EQ(differ, 0) << "kappa " << kappa << " rho " << rho << ": " << removed << " removed by PCL";
    EXPECT_EQ(b, c);
    EXPECT_GT(removed, 0);
  }
}

TEST(PostProcess, DenoisersReduceTheNoise) {
  const PointCloud in = noisy_plane(12000, 0, 3);
  const double before = rmse_to_plane(in);
  ASSERT_NEAR(before, kSigma, 0.01);
  for (const std::string denoiser : {"mls", "fast_mls"}) {
    const PointCloud out = PostProcessor(config("none", denoiser), registry()).process(in);
    ASSERT_EQ(out.size(), in.size());
    const double after = rmse_to_plane(out);
    EXPECT_LT(after, 0.4 * before) << denoiser << ": " << before << " -> " << after;
    ASSERT_EQ(out.normals.size(), out.size()) << denoiser;
    int aligned = 0;
    for (const auto& n : out.normals) aligned += std::abs(n.dot(kNormal)) > 0.98f;
    EXPECT_GT(aligned, static_cast<int>(out.size() * 99 / 100)) << denoiser;
    EXPECT_EQ(out.colors, in.colors) << denoiser;  // same points, same order
    // Points only move along the normal (projection), never sideways by much.
    double sideways = 0.0;
    for (std::size_t i = 0; i < in.size(); ++i) {
      const Eigen::Vector3f d = out.points[i] - in.points[i];
      sideways = std::max(sideways, static_cast<double>((d - d.dot(kNormal) * kNormal).norm()));
    }
    EXPECT_LT(sideways, 0.5) << denoiser;
  }
}

TEST(PostProcess, FastMlsAgreesWithPclMls) {
  const PointCloud in = noisy_plane(12000, 0, 4);
  const PointCloud pcl = PostProcessor(config("none", "mls"), registry()).process(in);
  for (const std::string weighting : {"uniform", "gaussian"}) {
    PostprocessConfig c = config("none", "fast_mls");
    c.denoiser_params = {{"weighting", weighting}};
    const PointCloud fast = PostProcessor(c, registry()).process(in);
    double diff = 0.0;
    for (std::size_t i = 0; i < in.size(); ++i) diff += (fast.points[i] - pcl.points[i]).squaredNorm();
    diff = std::sqrt(diff / static_cast<double>(in.size()));
    // Both fit planes to about 40 neighbours (PCL in a radius, ours the 40 nearest): they agree
    // to a fraction of the noise and reach a similar accuracy.
    EXPECT_LT(diff, 0.35 * kSigma) << weighting;
    EXPECT_NEAR(rmse_to_plane(fast), rmse_to_plane(pcl), 0.3 * rmse_to_plane(pcl)) << weighting;
  }
}

TEST(PostProcess, NoneAndNoneIsTheIdentity) {
  PointCloud in = noisy_plane(500, 10, 5);
  in.normals.assign(in.size(), Eigen::Vector3f(0, 0, 1));
  PostprocessStats stats;
  const PointCloud out = PostProcessor(config("none", "none"), registry()).process(in, &stats);
  EXPECT_EQ(out.points, in.points);
  EXPECT_EQ(out.normals, in.normals);
  EXPECT_EQ(out.colors, in.colors);
  ASSERT_EQ(out.scalars.size(), 1u);
  EXPECT_EQ(out.scalars[0].values, in.scalars[0].values);
  EXPECT_EQ(stats.graph_k, 0);  // nobody wanted the graph
}

TEST(PostProcess, TheGraphIsComputedOnlyWhenWantedAndRestrictedToTheKeptPoints) {
  const PointCloud in = noisy_plane(6000, 60, 6);
  PostprocessStats stats;
  // fast_sor reads the graph, "faulty" (fail = never) checks the one it gets against its cloud.
  PostprocessConfig c = config("fast_sor", "faulty");
  c.eta = 25;
  c.kappa = 30;
  PointCloud out = PostProcessor(c, registry()).process(in, &stats);
  EXPECT_GE(stats.graph_k, 30);  // max(kappa, eta), maybe with spare neighbours for the restriction
  EXPECT_GT(stats.outliers_removed, 0u);
  ASSERT_NE(out.scalar("graph_k"), nullptr);
  EXPECT_EQ(out.scalar("graph_k")->values.front(), 25.0f);  // restricted to eta
  EXPECT_EQ(out.scalar("graph_ok")->values.front(), 1.0f);

  // A graph-free filter first: the denoiser's graph is computed on the kept points.
  c = config("faulty_filter", "faulty");
  c.outlier_filter_params = {{"max_z", "55"}};
  out = PostProcessor(c, registry()).process(in, &stats);
  EXPECT_GT(stats.outliers_removed, 0u);
  EXPECT_EQ(stats.graph_k, c.eta);
  EXPECT_EQ(out.scalar("graph_k")->values.front(), static_cast<float>(c.eta));
  EXPECT_EQ(out.scalar("graph_ok")->values.front(), 1.0f);

  PostProcessor(config("sor", "mls"), registry()).process(noisy_plane(2000, 0), &stats);
  EXPECT_EQ(stats.graph_k, 0);  // PCL searches itself
}

TEST(PostProcess, AFailingPluginIsAnErrorNamingItAndTheInputIsUntouched) {
  const PointCloud in = noisy_plane(3000, 30, 7);
  const PointCloud copy = in;
  auto expect_error = [&](PostprocessConfig c, const std::string& who, const std::string& what) {
    try {
      PostProcessor(c, registry()).process(in);
      ADD_FAILURE() << "no error for " << who;
    } catch (const Error& e) {
      EXPECT_THAT(e.what(), HasSubstr(who));
      EXPECT_THAT(e.what(), HasSubstr(what));
    }
    EXPECT_EQ(in.points, copy.points);
    EXPECT_EQ(in.colors, copy.colors);
  };
  PostprocessConfig c = config("fast_sor", "faulty");
  c.denoiser_params = {{"fail", "run"}};
  expect_error(c, "denoiser 'faulty'", "faulty denoiser failed on purpose");
  c = config("faulty_filter", "fast_mls");
  c.outlier_filter_params = {{"fail", "run"}};
  expect_error(c, "outlier_filter 'faulty_filter'", "faulty filter failed on purpose");
  c.outlier_filter_params = {{"fail", "wrong_size"}};
  expect_error(c, "outlier_filter 'faulty_filter'", "returned 3031 flags for 3030 points");
}

TEST(PostProcess, UnknownOrBadPluginsFailAtConstruction) {
  EXPECT_THROW(PostProcessor(config("sorr", "none"), registry()), ConfigError);
  PostprocessConfig c = config("sor", "mls");
  c.denoiser_params = {{"order", "seven"}};
  EXPECT_THROW(PostProcessor(c, registry()), ConfigError);
  c = config("sor", "fast_mls");
  c.denoiser_params = {{"order", "1"}};  // mls's key, not fast_mls's
  EXPECT_THROW(PostProcessor(c, registry()), ConfigError);
}

TEST(PostProcess, StagesCanBeSwappedAtRunTime) {
  PostProcessor pp(config("sor", "mls"), registry());
  pp.set_denoiser("fast_mls", {{"weighting", "uniform"}});
  pp.set_outlier_filter("none");
  EXPECT_EQ(pp.denoiser(), "fast_mls");
  EXPECT_EQ(pp.outlier_filter(), "none");
  EXPECT_THROW(pp.set_denoiser("bogus"), ConfigError);
  EXPECT_EQ(pp.denoiser(), "fast_mls");  // the old stage stays
  PostprocessStats stats;
  pp.process(noisy_plane(1000, 0), &stats);
  EXPECT_EQ(stats.denoiser, "fast_mls");
  EXPECT_EQ(stats.outlier_filter, "none");
}

TEST(PostProcess, NonFinitePointsAreDroppedFirst) {
  PointCloud in = noisy_plane(2000, 0, 8);
  in.points[10].x() = std::numeric_limits<float>::quiet_NaN();
  in.points[20].z() = std::numeric_limits<float>::infinity();
  PostprocessStats stats;
  const PointCloud out = PostProcessor(config("fast_sor", "fast_mls"), registry()).process(in, &stats);
  EXPECT_EQ(stats.non_finite_removed, 2u);
  EXPECT_EQ(out.size() + stats.outliers_removed + 2, in.size());
  for (const auto& p : out.points) EXPECT_TRUE(p.allFinite());
}

TEST(PostProcess, TinyCloudsDoNotBreakAnyPlugin) {
  for (const std::size_t n : {0u, 1u, 2u, 3u, 7u}) {
    const PointCloud in = noisy_plane(static_cast<int>(n), 0, 9);
    for (const auto& [f, d] : {std::pair{"sor", "mls"}, std::pair{"fast_sor", "fast_mls"}}) {
      const PointCloud out = PostProcessor(config(f, d), registry()).process(in);
      EXPECT_LE(out.size(), n) << f << " + " << d << " on " << n << " points";
      for (const auto& p : out.points) EXPECT_TRUE(p.allFinite());
    }
  }
}

// The noisy plane spans 60 x 60 mm at ~0.55 mm spacing: 48 neighbours reach ~2.2 mm, so a 5 mm halo
// is about two kNN radii and 15 mm tiles cut it into about 16 tiles.
constexpr double kTile = 15.0, kHalo = 5.0;

bool same_cloud(const PointCloud& a, const PointCloud& b) {
  if (a.size() != b.size() || a.normals.size() != b.normals.size() || a.colors.size() != b.colors.size() ||
      a.scalars.size() != b.scalars.size())
    return false;
  return a.points == b.points && a.normals == b.normals && a.colors == b.colors;
}

TEST(TiledPostProcess, MatchesTheWholeCloudRunAwayFromRareBorderCases) {
  const PointCloud in = noisy_plane(12000, 60);
  const PostProcessor post(config("fast_sor", "fast_mls"), registry());
  const PointCloud whole = post.process(in);
  TiledPostProcessor tiled(post, kTile, kHalo);
  PostprocessStats st;
  const PointCloud out = tiled.update(in, &st);
  EXPECT_GE(st.tiles, 12u);
  EXPECT_EQ(st.tiles_processed, st.tiles);
  EXPECT_GT(st.tile_points, in.size());  // halos are read twice
  EXPECT_EQ(st.output_points, out.size());
  EXPECT_EQ(st.outliers_removed, in.size() - out.size());
  // The planted outliers go, as in the whole-cloud run; the noise drops as much.
  const ScalarField* planted = out.scalar("planted");
  ASSERT_NE(planted, nullptr);
  EXPECT_EQ(std::count_if(planted->values.begin(), planted->values.end(), [](float v) { return v > 0.5f; }), 0);
  EXPECT_NEAR(static_cast<double>(out.size()), static_cast<double>(whole.size()),
              0.005 * static_cast<double>(whole.size()));
  EXPECT_LT(rmse_to_plane(out), 1.05 * rmse_to_plane(whole));
  // Point by point (matched by the colour, which is the input index): nearly all results agree.
  std::map<int, Eigen::Vector3f> by_index;
  for (std::size_t i = 0; i < whole.size(); ++i)
    by_index[whole.colors[i][0] | whole.colors[i][1] << 8] = whole.points[i];
  std::size_t same = 0, found = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const auto it = by_index.find(out.colors[i][0] | out.colors[i][1] << 8);
    if (it == by_index.end()) continue;
    ++found;
    same += (it->second - out.points[i]).norm() < 1e-4f;
  }
  EXPECT_GT(found, out.size() * 99 / 100);
  EXPECT_GT(same, found * 97 / 100);
}

TEST(TiledPostProcess, OnlyChangedTilesAreRedoneAndTheResultDoesNotDependOnTheUpdates) {
  const PointCloud full = noisy_plane(12000, 60, 2);
  // A first version: the points with x < 30 only (the other half arrives later).
  std::vector<std::uint8_t> left(full.size());
  for (std::size_t i = 0; i < full.size(); ++i) left[i] = full.points[i].x() < 30.0f;
  PointCloud part;
  for (std::size_t i = 0; i < full.size(); ++i)
    if (left[i]) {
      part.points.push_back(full.points[i]);
      part.colors.push_back(full.colors[i]);
    }
  PointCloud full_rgb = full;
  full_rgb.scalars.clear();  // the same attributes as `part`
  const PostProcessor post(config("fast_sor", "fast_mls"), registry());
  TiledPostProcessor incremental(post, kTile, kHalo);
  PostprocessStats s1, s2, s3;
  incremental.update(part, &s1);
  const PointCloud inc = incremental.update(full_rgb, &s2);
  // Tiles well inside the left half (their halo unchanged) are not redone.
  EXPECT_LT(s2.tiles_processed, s2.tiles);
  EXPECT_GT(s2.tiles_processed, 0u);
  TiledPostProcessor fresh(post, kTile, kHalo);
  EXPECT_TRUE(same_cloud(inc, fresh.update(full_rgb)));
  // Nothing changed: nothing redone, the same cloud.
  EXPECT_TRUE(same_cloud(inc, incremental.update(full_rgb, &s3)));
  EXPECT_EQ(s3.tiles_processed, 0u);
  // One point moved: only the tiles whose halo box holds it (at most 8) and the sparse tiles (stray
  // points) that read the points of their neighbouring tiles.
  PointCloud moved = full_rgb;
  moved.points[0].z() += 0.01f;
  PostprocessStats s4;
  incremental.update(moved, &s4);
  EXPECT_GE(s4.tiles_processed, 1u);
  EXPECT_LT(s4.tiles_processed, s4.tiles / 2);
}

TEST(TiledPostProcess, InterruptedTilesAreRedoneByTheNextUpdate) {
  const PointCloud in = noisy_plane(6000, 0, 3);
  const PostProcessor post(config("fast_sor", "fast_mls"), registry());
  TiledPostProcessor tiled(post, kTile, kHalo);
  const std::atomic<bool> stop{true};
  PostprocessStats st;
  EXPECT_TRUE(tiled.update(in, &st, &stop).empty());
  EXPECT_EQ(st.tiles_processed, 0u);
  TiledPostProcessor fresh(post, kTile, kHalo);
  EXPECT_TRUE(same_cloud(tiled.update(in, &st), fresh.update(in)));
  EXPECT_EQ(st.tiles_processed, st.tiles);
}

TEST(TiledPostProcess, ASwappedStageInvalidatesEveryTile) {
  const PointCloud in = noisy_plane(4000, 0, 4);
  PostProcessor post(config("fast_sor", "fast_mls"), registry());
  TiledPostProcessor tiled(post, kTile, kHalo);
  tiled.update(in);
  post.set_denoiser("none");
  PostprocessStats st;
  const PointCloud out = tiled.update(in, &st);
  EXPECT_EQ(st.tiles_processed, st.tiles);
  EXPECT_EQ(st.denoiser, "none");
  EXPECT_TRUE(same_cloud(out, TiledPostProcessor(post, kTile, kHalo).update(in)));
}

TEST(TiledPostProcess, BadTileSizesAreRefusedAndNonFinitePointsDropped) {
  const PostProcessor post(config("none", "none"), registry());
  EXPECT_THROW(TiledPostProcessor(post, 0.0, 0.0), InputError);
  EXPECT_THROW(TiledPostProcessor(post, 5.0, 5.0), InputError);
  EXPECT_THROW(TiledPostProcessor(post, std::nan(""), 1.0), InputError);
  EXPECT_THROW(TiledPostProcessor(post, 5.0, -1.0), InputError);
  PointCloud in = noisy_plane(500, 0, 5);
  in.points[7] = Eigen::Vector3f(std::nanf(""), 0.0f, 0.0f);
  TiledPostProcessor tiled(post, kTile, kHalo);
  PostprocessStats st;
  const PointCloud out = tiled.update(in, &st);
  EXPECT_EQ(out.size(), in.size() - 1);
  EXPECT_EQ(st.non_finite_removed, 1u);
  EXPECT_TRUE(tiled.update(PointCloud{}).empty());
}

}  // namespace
}  // namespace qdslam
