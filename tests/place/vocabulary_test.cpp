// Vocabulary training, transform and scoring on synthetic descriptors and textures.
#include <gtest/gtest.h>

#include <numeric>
#include <random>

#include "core/base/error.hpp"
#include "place_fixtures.hpp"

namespace qdslam {
namespace {

using test::descriptors_of;
using test::moved_view;
using test::small_vocabulary;
using test::textured_image;

// Depth of every leaf, walking the tree from the root.
std::vector<int> leaf_depths(const Vocabulary& v) {
  std::vector<int> depth(v.num_nodes(), 0), leaves;
  for (std::size_t i = 0; i < v.num_nodes(); ++i) {
    const auto& n = v.nodes()[i];
    if (n.num_children == 0) leaves.push_back(depth[i]);
    for (std::uint32_t c = n.first_child; c < n.first_child + n.num_children; ++c) depth[c] = depth[i] + 1;
  }
  return leaves;
}

// Descriptors around `clusters` random prototypes, each bit flipped with probability 5%.
std::vector<cv::Mat> clustered_descriptors(int clusters, int per_cluster, int images, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<std::array<std::uint8_t, 32>> protos(static_cast<std::size_t>(clusters));
  for (auto& p : protos)
    for (auto& b : p) b = static_cast<std::uint8_t>(rng());
  std::vector<cv::Mat> out(static_cast<std::size_t>(images));
  for (int im = 0; im < images; ++im) {
    cv::Mat d(clusters * per_cluster / images, 32, CV_8UC1);
    for (int r = 0; r < d.rows; ++r) {
      const auto& p = protos[static_cast<std::size_t>(rng() % static_cast<unsigned>(clusters))];
      for (int j = 0; j < 32; ++j) {
        std::uint8_t b = p[static_cast<std::size_t>(j)];
        for (int bit = 0; bit < 8; ++bit)
          if (rng() % 20 == 0) b ^= static_cast<std::uint8_t>(1u << bit);
        d.at<std::uint8_t>(r, j) = b;
      }
    }
    out[static_cast<std::size_t>(im)] = d;
  }
  return out;
}

TEST(Vocabulary, TreeHasTheConfiguredShape) {
  VocabularyParams p;
  p.branching = 4;
  p.levels = 3;
  const Vocabulary v = Vocabulary::train(clustered_descriptors(64, 40, 8, 3), p);
  EXPECT_EQ(v.branching(), 4);
  EXPECT_EQ(v.levels(), 3);
  EXPECT_EQ(v.nodes()[0].num_children, 4u);
  const std::vector<int> depths = leaf_depths(v);
  EXPECT_EQ(depths.size(), v.num_words());
  // Plenty of distinct descriptors under every node: a full tree, all words at depth L.
  EXPECT_EQ(v.num_words(), 64u);
  EXPECT_EQ(v.num_nodes(), 1u + 4u + 16u + 64u);
  for (int d : depths) EXPECT_EQ(d, 3);
  for (const auto& n : v.nodes()) EXPECT_LE(n.num_children, 4u);
}

TEST(Vocabulary, FewDescriptorsGiveAShallowerTree) {
  VocabularyParams p;
  p.branching = 10;
  p.levels = 4;
  const Vocabulary v = Vocabulary::train(clustered_descriptors(3, 30, 3, 4), p);
  EXPECT_LE(v.num_words(), 90u);
  for (int d : leaf_depths(v)) EXPECT_LE(d, 4);
  EXPECT_GT(v.num_words(), 3u);
}

TEST(Vocabulary, TrainingIsDeterministicForAFixedSeed) {
  const auto data = test::training_descriptors(6);
  VocabularyParams p = test::small_params();
  const Vocabulary a = Vocabulary::train(data, p);
  const Vocabulary b = Vocabulary::train(data, p);
  EXPECT_EQ(a.serialize(), b.serialize());
  p.seed = 99;
  const Vocabulary c = Vocabulary::train(data, p);
  EXPECT_NE(a.serialize(), c.serialize());
}

TEST(Vocabulary, IdfWeightsFavourRareWords) {
  const Vocabulary& v = small_vocabulary();
  float lo = 1e9f, hi = -1.0f;
  for (WordId w = 0; w < v.num_words(); ++w) {
    lo = std::min(lo, v.word_weight(w));
    hi = std::max(hi, v.word_weight(w));
  }
  EXPECT_GE(lo, 0.0f);
  EXPECT_LE(hi, std::log(16.0f) + 1e-5f);  // 16 training images
  EXPECT_GT(hi, lo);
}

TEST(Vocabulary, TransformIsDeterministicSortedAndNormalised) {
  const Vocabulary& v = small_vocabulary();
  const cv::Mat d = descriptors_of(textured_image(1));
  const BowVector a = v.transform(d), b = v.transform(d.clone());
  EXPECT_EQ(a, b);
  ASSERT_GT(a.size(), 20u);
  double sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    sum += a.entries[i].weight;
    EXPECT_GT(a.entries[i].weight, 0.0f);
    EXPECT_LT(a.entries[i].word, v.num_words());
    if (i) {
      EXPECT_LT(a.entries[i - 1].word, a.entries[i].word);
    }
  }
  EXPECT_NEAR(sum, 1.0, 1e-5);
  EXPECT_NEAR(bow_score(a, a), 1.0, 1e-5);
}

TEST(Vocabulary, DirectIndexGroupsEveryFeatureOnce) {
  const Vocabulary& v = small_vocabulary();
  const cv::Mat d = descriptors_of(textured_image(2));
  DirectIndex direct;
  const BowVector bow = v.transform(d, 2, direct);
  EXPECT_EQ(bow, v.transform(d));
  std::vector<int> all;
  for (const auto& [node, features] : direct) {
    EXPECT_LT(node, v.num_nodes());
    all.insert(all.end(), features.begin(), features.end());
  }
  std::sort(all.begin(), all.end());
  std::vector<int> expected(static_cast<std::size_t>(d.rows));
  std::iota(expected.begin(), expected.end(), 0);
  EXPECT_EQ(all, expected);
  EXPECT_LE(direct.size(), 100u);  // 10^2 nodes at level 2
  // At the word level the direct index holds exactly the words of the vector's features.
  v.transform(d, v.levels(), direct);
  for (const auto& [node, features] : direct) EXPECT_EQ(v.nodes()[node].num_children, 0u);
}

// Only about half the features of a moved view are detected again, and a greedy descent keeps
// ~80% of those under the same node per level: ~0.3 is what the same place scores with 10^4
// words. Other places of the same generator share generic words (blob corners) and score less.
TEST(Vocabulary, SamePlaceScoresMuchHigherThanAnotherPlace) {
  const Vocabulary& v = small_vocabulary();
  double worst_same = 1.0, best_other = 0.0, mean_same = 0.0, mean_other = 0.0;
  constexpr unsigned kN = 8;
  for (unsigned s = 1; s <= kN; ++s) {
    const cv::Mat img = textured_image(s);
    const BowVector a = v.transform(descriptors_of(img));
    const BowVector moved = v.transform(descriptors_of(moved_view(img, s)));
    const BowVector other = v.transform(descriptors_of(textured_image(s + 100)));
    const double same = bow_score(a, moved), diff = bow_score(a, other);
    EXPECT_NEAR(same, bow_score(moved, a), 1e-9);
    worst_same = std::min(worst_same, same);
    best_other = std::max(best_other, diff);
    mean_same += same / kN;
    mean_other += diff / kN;
  }
  std::printf("same place: worst %.3f mean %.3f; other place: best %.3f mean %.3f\n", worst_same, mean_same, best_other,
              mean_other);
  EXPECT_GT(worst_same, 1.25 * best_other);
  EXPECT_GT(mean_same, 1.6 * mean_other);
}

TEST(Vocabulary, RejectsBadInput) {
  const Vocabulary& v = small_vocabulary();
  EXPECT_THROW(v.transform(cv::Mat(10, 16, CV_8UC1, cv::Scalar(0))), InputError);
  EXPECT_THROW(v.transform(cv::Mat(10, 32, CV_32FC1, cv::Scalar(0))), InputError);
  EXPECT_TRUE(v.transform(cv::Mat()).empty());
  EXPECT_THROW(Vocabulary().transform(cv::Mat(1, 32, CV_8UC1, cv::Scalar(0))), InputError);
  EXPECT_THROW(Vocabulary::train({}, test::small_params()), InputError);
  VocabularyParams p;
  p.branching = 1;
  EXPECT_THROW(Vocabulary::train(test::training_descriptors(1), p), ConfigError);
  p.branching = 64;
  p.levels = 6;
  EXPECT_THROW(p.check(), ConfigError);
}

}  // namespace
}  // namespace qdslam
