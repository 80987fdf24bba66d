// The projection search: its candidates run in parallel, and the matches must be those of one loop
// over them in order (a keypoint claimed twice keeps the closer descriptor, the earlier on a tie).
#include "core/tracking/search.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <random>

#include "core/features/matching.hpp"
#include "dense/dense_test_scene.hpp"

namespace qdslam {
namespace {

constexpr int kWidth = 640, kHeight = 480, kLevels = 8;

struct SearchScene {
  PinholeCamera camera{test::test_intrinsics(kWidth, kHeight, 500.0)};
  FrameData frame;
  std::vector<MapSnapshot::LandmarkView> landmarks;
  std::vector<SearchCandidate> candidates;
  std::vector<LandmarkId> matches;  // before the search: some keypoints taken
};

// Keypoints with random descriptors; landmarks placed on their rays (a few pixels off) with their
// descriptor and a few bits flipped, several per keypoint (claims that collide), some outside the
// image, some without a descriptor; a tenth of the keypoints matched beforehand.
SearchScene make_scene(unsigned seed) {
  SearchScene s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(4.0, kWidth - 4.0), uy(4.0, kHeight - 4.0), off(-3.0, 3.0), depth(2.0, 8.0);
  std::uniform_int_distribution<int> octave(0, kLevels - 1), byte(0, 255), flips(0, 40), bit(0, 255);
  FrameData& f = s.frame;
  f.width = kWidth;
  f.height = kHeight;
  for (int l = 0; l < kLevels; ++l) f.level_scales.push_back(std::pow(1.2, l));
  const int n = 1500;
  f.descriptors = cv::Mat(n, 32, CV_8U);
  for (int k = 0; k < n; ++k) {
    cv::KeyPoint kp(static_cast<float>(ux(rng)), static_cast<float>(uy(rng)), 31.f);
    kp.octave = octave(rng);
    f.keypoints.push_back(kp);
    for (int b = 0; b < 32; ++b) f.descriptors.at<std::uint8_t>(k, b) = static_cast<std::uint8_t>(byte(rng));
    const auto ray = s.camera.unproject({kp.pt.x, kp.pt.y});
    f.normalized.push_back(ray ? Eigen::Vector2d(ray->x(), ray->y()) : Eigen::Vector2d(0, 0));
  }
  f.grid = FeatureGrid(f.keypoints, kWidth, kHeight, 16);
  std::uniform_int_distribution<int> pick(0, n - 1);
  const int m = 3000;
  s.landmarks.resize(m);
  for (int i = 0; i < m; ++i) {
    MapSnapshot::LandmarkView& lm = s.landmarks[static_cast<std::size_t>(i)];
    lm.id = static_cast<LandmarkId>(100 + i);
    const int k = pick(rng) % 700;  // crowded: ~4 landmarks per keypoint of the first 700
    const auto& kp = f.keypoints[static_cast<std::size_t>(k)];
    const double x = i % 97 == 0 ? kWidth + 50.0 : kp.pt.x + off(rng), y = kp.pt.y + off(rng);
    const auto ray = s.camera.unproject({x, y});
    const double z = depth(rng);
    lm.p_w = ray ? Eigen::Vector3d(ray->x() * z, ray->y() * z, z) : Eigen::Vector3d(50.0, 0.0, 1.0);
    // The mean viewing direction, camera to landmark; every tenth seen at 70 degrees (dropped).
    lm.normal = lm.p_w.normalized();
    if (i % 10 == 3)
      lm.normal = (lm.normal + 2.8 * lm.normal.cross(Eigen::Vector3d::UnitX()).normalized()).normalized();
    // Every eleventh seen from too close (dropped by the distance check).
    lm.min_distance = i % 11 == 5 ? 2.0 * z : 0.5 * z;
    lm.max_distance = 1.5 * z;
    if (i % 53 != 0) {
      lm.descriptor = f.descriptors.row(k).clone();
      for (int b = flips(rng); b > 0; --b) {
        const int at = bit(rng);
        lm.descriptor.at<std::uint8_t>(0, at / 8) ^= static_cast<std::uint8_t>(1u << (at % 8));
      }
    }
  }
  for (const auto& lm : s.landmarks)
    s.candidates.push_back({&lm, lm.id % 3 == 0 ? -1 : static_cast<int>(lm.id % kLevels)});
  s.matches.assign(static_cast<std::size_t>(n), kNoId);
  for (int k = 0; k < n; k += 10) s.matches[static_cast<std::size_t>(k)] = 1;
  return s;
}

// The search as one loop over the candidates in order (what the parallel search must equal).
int search_in_order(const SearchScene& s, const ProjectionSearchOptions& o, std::vector<LandmarkId>& matches,
                    std::vector<char>& in_image) {
  const FrameData& f = s.frame;
  const int levels = static_cast<int>(f.level_scales.size());
  const double log_scale = std::log(f.level_ratio());
  std::vector<int> best_dist(f.size(), std::numeric_limits<int>::max());
  for (std::size_t k = 0; k < f.size(); ++k)
    if (matches[k] != kNoId) best_dist[k] = -1;
  std::vector<int> winner(f.size(), -1), near;
  in_image.assign(s.candidates.size(), 0);
  for (std::size_t c = 0; c < s.candidates.size(); ++c) {
    const auto& lm = *s.candidates[c].landmark;
    const auto px = s.camera.project(lm.p_w);  // T_c_w is the identity
    if (!px || !s.camera.in_image(*px)) continue;
    in_image[c] = 1;
    if (lm.descriptor.empty()) continue;
    int level = s.candidates[c].level_hint;
    double view_cos = 1.0;
    if (o.view_checks) {
      const double dist = lm.p_w.norm();
      if (dist < 0.8 * lm.min_distance || dist > 1.2 * lm.max_distance) continue;
      view_cos = lm.p_w.dot(lm.normal) / dist;
      if (view_cos < 0.5) continue;
      if (level < 0) level = static_cast<int>(std::ceil(std::log(lm.max_distance / dist) / log_scale));
    }
    // A known level: the window scaled by it, and the levels next to it; else every level.
    const bool known = level >= 0;
    const int at = std::min(std::max(level, 0), levels - 1);
    const int lo = known ? std::max(at - 1, 0) : 0, hi = known ? std::min(at + 1, levels - 1) : levels - 1;
    const double radius =
        o.radius_px * (known ? f.level_scales[static_cast<std::size_t>(at)] : 1.0) * (view_cos < 0.998 ? 1.25 : 1.0);
    f.grid.query({static_cast<float>(px->x()), static_cast<float>(px->y())}, static_cast<float>(radius), lo, hi, near);
    // The free keypoints in the window by descriptor distance, ties in window order: the first is
    // the best, the next the second best.
    struct Near {
      int distance, keypoint, level;
    };
    std::vector<Near> ranked;
    for (int k : near)
      if (best_dist[static_cast<std::size_t>(k)] >= 0)
        ranked.push_back({orb_distance(lm.descriptor.ptr<std::uint8_t>(), f.descriptors.ptr<std::uint8_t>(k)), k,
                          f.keypoints[static_cast<std::size_t>(k)].octave});
    std::stable_sort(ranked.begin(), ranked.end(),
                     [](const Near& a, const Near& b) { return a.distance < b.distance; });
    if (ranked.empty() || ranked[0].distance > o.max_distance) continue;
    if (ranked.size() > 1 && ranked[0].level == ranked[1].level && ranked[0].distance > o.ratio * ranked[1].distance)
      continue;
    const int best = ranked[0].distance, best_k = ranked[0].keypoint;
    if (best < best_dist[static_cast<std::size_t>(best_k)]) {
      best_dist[static_cast<std::size_t>(best_k)] = best;
      winner[static_cast<std::size_t>(best_k)] = static_cast<int>(c);
    }
  }
  int added = 0;
  for (std::size_t k = 0; k < f.size(); ++k)
    if (winner[k] >= 0) {
      matches[k] = s.candidates[static_cast<std::size_t>(winner[k])].landmark->id;
      ++added;
    }
  return added;
}

TEST(ProjectionSearch, InParallelItMatchesAsOneLoopInOrder) {
  for (unsigned seed = 1; seed <= 3; ++seed) {
    for (const bool view_checks : {false, true}) {
      const SearchScene s = make_scene(seed);
      ProjectionSearchOptions o;
      o.view_checks = view_checks;
      o.radius_px = 6.0;
      std::vector<LandmarkId> expected = s.matches, got = s.matches;
      std::vector<char> expected_in, got_in;
      double helpers_ms = 0.0;
      const int n_expected = search_in_order(s, o, expected, expected_in);
      const int n_got =
          search_by_projection(s.frame, s.camera, SE3d::Identity(), s.candidates, o, got, &got_in, &helpers_ms);
      ASSERT_GT(n_expected, 200) << "the scene must hold matches to compare";
      EXPECT_EQ(n_got, n_expected) << "seed " << seed;
      EXPECT_EQ(got, expected) << "seed " << seed << (view_checks ? ", view checks" : "");
      EXPECT_EQ(got_in, expected_in);
      EXPECT_GE(helpers_ms, 0.0);
      // Claims collided: fewer matches than candidates that found a keypoint.
      EXPECT_LT(n_got, static_cast<int>(s.candidates.size()) / 2);
    }
  }
}

TEST(ProjectionSearch, NoCandidatesNoMatches) {
  const SearchScene s = make_scene(4);
  std::vector<LandmarkId> m = s.matches;
  std::vector<char> in_image{1, 1};
  EXPECT_EQ(search_by_projection(s.frame, s.camera, SE3d::Identity(), {}, {}, m, &in_image), 0);
  EXPECT_EQ(m, s.matches);
  EXPECT_TRUE(in_image.empty());
}

}  // namespace
}  // namespace qdslam
