// Bag-of-words vectors: the sparse, L1-normalised tf-idf histogram of a frame's visual words,
// the direct index (features grouped by vocabulary node, for guided matching) and their score.
#pragma once

#include <cstdint>
#include <map>
#include <vector>

namespace qdslam {

using WordId = std::uint32_t;  // index of a leaf of the vocabulary tree, in [0, num_words)
using NodeId = std::uint32_t;  // index of a node of the vocabulary tree (0 = root)

struct BowEntry {
  WordId word = 0;
  float weight = 0.0f;  // tf-idf weight, > 0
  bool operator==(const BowEntry&) const = default;
};

// Sorted by word, one entry per word, weights summing to 1 (empty for a frame without features
// or whose words all have zero weight).
struct BowVector {
  std::vector<BowEntry> entries;

  bool empty() const { return entries.empty(); }
  std::size_t size() const { return entries.size(); }
  bool operator==(const BowVector&) const = default;
};

// Feature indices (rows of the descriptor matrix) per vocabulary node at one tree level: two
// frames' features are only worth comparing when they fall under the same node.
using DirectIndex = std::map<NodeId, std::vector<int>>;

// DBoW2's L1 score, 1 - 0.5 * |a - b|_1, in [0, 1] (1 = same words in the same proportions).
// For L1-normalised vectors it equals the sum over shared words of min(a_w, b_w), which is how
// it is computed: only shared words cost anything.
double bow_score(const BowVector& a, const BowVector& b);

}  // namespace qdslam
