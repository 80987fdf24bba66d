// FlatMap (a landmark's observations) against std::map: the same contents and the same order
// after any sequence of inserts, overwrites and erases.
#include "core/map/flat_map.hpp"

#include <gtest/gtest.h>

#include <map>
#include <random>
#include <stdexcept>
#include <vector>

namespace qdslam {
namespace {

TEST(FlatMap, BehavesAsStdMapUnderRandomEdits) {
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> key(0, 40), op(0, 3);
  FlatMap<unsigned, int> flat;
  std::map<unsigned, int> ref;
  for (int step = 0; step < 5000; ++step) {
    const auto k = static_cast<unsigned>(key(rng));
    switch (op(rng)) {
      case 0:
      case 1:
        flat[k] = step;
        ref[k] = step;
        break;
      case 2:
        EXPECT_EQ(flat.erase(k), ref.erase(k)) << step;
        break;
      default:
        if (auto it = flat.find(k); it != flat.end()) {
          flat.erase(it);
          ref.erase(k);
        } else {
          EXPECT_EQ(ref.count(k), 0u) << step;
        }
    }
    ASSERT_EQ(flat.size(), ref.size()) << step;
    ASSERT_EQ(flat.empty(), ref.empty());
    EXPECT_EQ(flat.count(k), ref.count(k)) << step;
    if (ref.count(k)) EXPECT_EQ(flat.at(k), ref.at(k)) << step;
  }
  std::vector<std::pair<unsigned, int>> a(flat.begin(), flat.end()), b(ref.begin(), ref.end());
  EXPECT_EQ(a, b);  // contents and order
  EXPECT_THROW((void)flat.at(1000), std::out_of_range);
  FlatMap<unsigned, int> copy = flat;
  EXPECT_TRUE(copy == flat);
  copy[1000] = 1;
  EXPECT_FALSE(copy == flat);
}

}  // namespace
}  // namespace qdslam
