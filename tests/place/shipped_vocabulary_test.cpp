// The vocabulary shipped in config/ loads, has the documented shape and tells places apart.
#include <gtest/gtest.h>

#include <chrono>

#include "core/place/keyframe_database.hpp"
#include "place_fixtures.hpp"

namespace qdslam {
namespace {

TEST(ShippedVocabulary, LoadsWithTheDocumentedShapeAndRecognisesPlaces) {
  const auto t0 = std::chrono::steady_clock::now();
  const Vocabulary v = Vocabulary::load(QDSLAM_SOURCE_DIR "/config/orb_vocabulary.qdvoc");
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::printf("loaded in %.2f ms\n", ms);
  EXPECT_EQ(v.branching(), 8);
  EXPECT_EQ(v.levels(), 5);
  EXPECT_GT(v.num_words(), 30000u);
  EXPECT_LE(v.num_words(), 32768u);

  // Trained on synthetic laparoscopy, it still ranks moved views of unseen textures right.
  KeyframeDatabase db(v.num_words());
  std::vector<BowVector> queries;
  for (unsigned s = 0; s < 10; ++s) {
    const cv::Mat img = test::textured_image(s + 1);
    db.add(s, v.transform(test::descriptors_of(img)));
    queries.push_back(v.transform(test::descriptors_of(test::moved_view(img, s))));
  }
  for (unsigned s = 0; s < 10; ++s) EXPECT_EQ(db.query(queries[s], 1).at(0).id, s) << "place " << s;
}

}  // namespace
}  // namespace qdslam
