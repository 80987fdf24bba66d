// The keyframe database: ranking among places, erase, limits and thresholds.
#include "core/place/keyframe_database.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "core/base/error.hpp"
#include "place_fixtures.hpp"

namespace qdslam {
namespace {

using test::descriptors_of;
using test::moved_view;
using test::textured_image;

constexpr unsigned kPlaces = 20;

BowVector bow_of(const cv::Mat& img) { return test::small_vocabulary().transform(descriptors_of(img)); }

class Database : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    for (unsigned s = 0; s < kPlaces; ++s) {
      const cv::Mat img = textured_image(s + 1);
      keyframes_.push_back(bow_of(img));
      queries_.push_back(bow_of(moved_view(img, 50 + s)));
    }
  }
  static std::vector<BowVector> keyframes_, queries_;
};
std::vector<BowVector> Database::keyframes_, Database::queries_;

TEST_F(Database, ReturnsTheRightKeyframeFirstAmongTwenty) {
  KeyframeDatabase db(test::small_vocabulary().num_words());
  for (unsigned s = 0; s < kPlaces; ++s) db.add(100 + 3 * s, keyframes_[s]);
  EXPECT_EQ(db.size(), kPlaces);
  for (unsigned s = 0; s < kPlaces; ++s) {
    const auto r = db.query(queries_[s], 5);
    ASSERT_EQ(r.size(), 5u);
    EXPECT_EQ(r[0].id, 100 + 3 * s) << "place " << s;
    EXPECT_NEAR(r[0].score, bow_score(queries_[s], keyframes_[s]), 1e-5);
    EXPECT_GT(r[0].common_words, 0);
    for (std::size_t i = 1; i < r.size(); ++i) EXPECT_GE(r[i - 1].score, r[i].score);
    EXPECT_GT(r[0].score, r[1].score * 1.3) << "place " << s;
  }
}

TEST_F(Database, EraseAndReplace) {
  KeyframeDatabase db(test::small_vocabulary().num_words());
  for (unsigned s = 0; s < kPlaces; ++s) db.add(s, keyframes_[s]);
  EXPECT_TRUE(db.erase(4));
  EXPECT_FALSE(db.erase(4));
  EXPECT_FALSE(db.contains(4));
  EXPECT_EQ(db.size(), kPlaces - 1);
  for (const auto& c : db.query(queries_[4], 100)) EXPECT_NE(c.id, 4u);
  // Re-adding id 7 with place 4's vector: a query for place 4 now finds id 7, and nothing of the old 7 is left.
  db.add(7, keyframes_[4]);
  EXPECT_EQ(db.size(), kPlaces - 1);
  EXPECT_EQ(db.query(queries_[4], 1).at(0).id, 7u);
  const auto r7 = db.query(keyframes_[4], 100);
  EXPECT_NEAR(r7.at(0).score, 1.0, 1e-5);
  db.clear();
  EXPECT_EQ(db.size(), 0u);
  EXPECT_TRUE(db.query(queries_[0], 10).empty());
}

TEST_F(Database, OnlyKeyframesSharingWordsAndAboveTheMinimumScore) {
  KeyframeDatabase db(test::small_vocabulary().num_words());
  for (unsigned s = 0; s < kPlaces; ++s) db.add(s, keyframes_[s]);
  const auto all = db.query(queries_[2], 1000);
  EXPECT_LE(all.size(), kPlaces);
  const double cut = (all.at(0).score + all.at(1).score) / 2;
  const auto top = db.query(queries_[2], 1000, cut);
  ASSERT_EQ(top.size(), 1u);
  EXPECT_EQ(top[0].id, 2u);
  // A vector whose only word no keyframe holds finds nothing.
  KeyframeDatabase one(test::small_vocabulary().num_words());
  one.add(1, BowVector{{{0, 1.0f}}});
  EXPECT_TRUE(one.query(BowVector{{{1, 1.0f}}}, 10).empty());
  EXPECT_EQ(one.query(BowVector{{{0, 1.0f}}}, 10).size(), 1u);
  EXPECT_THROW(one.add(2, BowVector{{{static_cast<WordId>(one.num_words()), 1.0f}}}), InputError);
}

// Local mapping adds and culls while tracking queries: every answer is consistent with some state
// of the database (the always-present keyframe 0 is found for its own place, scores in [0, 1]).
TEST_F(Database, ConcurrentAddEraseAndQuery) {
  KeyframeDatabase db(test::small_vocabulary().num_words());
  db.add(0, keyframes_[0]);
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    for (int round = 0; round < 200; ++round)
      for (unsigned s = 1; s < kPlaces; ++s) {
        if (round % 2 == 0) {
          db.add(s, keyframes_[s]);
        } else {
          db.erase(s);
        }
      }
    stop = true;
  });
  int queries = 0;
  while (!stop) {
    const auto r = db.query(queries_[0], 3);
    ASSERT_FALSE(r.empty());
    EXPECT_EQ(r[0].id, 0u);
    for (const auto& c : r) EXPECT_LE(c.score, 1.0);
    ++queries;
  }
  writer.join();
  EXPECT_GT(queries, 0);
  EXPECT_EQ(db.size(), 1u);  // the last round erased 1..19
}

}  // namespace
}  // namespace qdslam
