// The real Hamlyn heart-phantom stereo pair, densified as one keyframe pair: a non-empty cloud at
// plausible depths. The data must be present (QDSLAM_DATA_DIR); a missing folder fails the test.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "core/dense/densifier.hpp"
#include "core/features/orb_extractor.hpp"
#include "core/image/preprocess.hpp"
#include "core/io/stereo_pair.hpp"
#include "plugins/ncc/ncc_matcher.hpp"

namespace qdslam {
namespace {

const std::string kDir = std::string(QDSLAM_DATA_DIR) + "/hamlyn_heart_phantom_pair";

TEST(HamlynPair, DensifiesAtPlausibleDepths) {
  ASSERT_TRUE(std::filesystem::is_directory(kDir)) << "missing real data: " << kDir;
  const StereoPair p = load_hamlyn_pair(kDir);
  // The pipeline's pre-processing: green/blue monochrome, specular highlights and the dark
  // border masked. (The data set's own mask is a small region of interest, not a validity mask.)
  const Preprocessor pre(PreprocessConfig{});
  const PreprocessedFrame left = pre.process(p.left), right = pre.process(p.right);
  const FrameFeatures f = OrbExtractor(FeatureConfig{}).extract(left.gray, left.valid_mask);
  PairInput in{.gray_first = left.gray,
               .valid_first = left.valid_mask,
               .color_first = p.left,
               .gray_second = right.gray,
               .valid_second = right.valid_mask,
               .cam_first = PinholeCamera(p.left_intrinsics),
               .cam_second = PinholeCamera(p.right_intrinsics),
               .T_second_first = p.T_r_l,
               .features_first = f.keypoints,
               .known_points_first = {},
               // No map here: the pair mode takes the expected scene depth from the user; the
               // search then spans [40, 160] mm.
               .median_depth = 80.0,
               .rays_first = nullptr,
               .rays_second = nullptr};
  const PairResult r = densify_pair(in, DensifyConfig{}, NccMatcher(NccOptions{}));
  ASSERT_TRUE(r.reason.empty()) << r.reason;
  std::printf("%s\n", r.summary.c_str());
  EXPECT_GT(r.feature_matches, 100u);
  EXPECT_GT(r.cloud_first.size(), 20000u);  // of 360 x 288 = 104k pixels
  std::vector<float> z;
  for (const auto& q : r.cloud_first.points) z.push_back(q.z());
  std::sort(z.begin(), z.end());
  const float p05 = z[z.size() / 20], med = z[z.size() / 2], p95 = z[z.size() * 19 / 20];
  std::printf("hamlyn: %zu points, %zu feature matches, depth p5 %.1f median %.1f p95 %.1f mm\n", z.size(),
              r.feature_matches, p05, med, p95);
  EXPECT_GT(p05, 40.0f);
  EXPECT_LT(p95, 150.0f);
  EXPECT_GT(med, 50.0f);
  EXPECT_LT(med, 120.0f);
}

}  // namespace
}  // namespace qdslam
