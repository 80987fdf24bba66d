// Vocabulary look-ups: descending the tree, tf-idf bag-of-words vectors and their L1 score.
#include "core/place/vocabulary.hpp"

#include <algorithm>
#include <string>

#include "core/base/error.hpp"
#include "core/features/matching.hpp"

namespace qdslam {

double bow_score(const BowVector& a, const BowVector& b) {
  double s = 0.0;
  auto ia = a.entries.begin(), ib = b.entries.begin();
  while (ia != a.entries.end() && ib != b.entries.end()) {
    if (ia->word < ib->word) {
      ++ia;
    } else if (ib->word < ia->word) {
      ++ib;
    } else {
      s += std::min(ia->weight, ib->weight);
      ++ia;
      ++ib;
    }
  }
  return std::clamp(s, 0.0, 1.0);
}

WordId Vocabulary::descend(const std::uint8_t* descriptor, int level, NodeId* path_node) const {
  NodeId n = 0;
  int depth = 0;
  while (nodes_[n].num_children > 0) {
    const Node& node = nodes_[n];
    NodeId best = node.first_child;
    int best_d = 257;
    for (NodeId c = node.first_child; c < node.first_child + node.num_children; ++c) {
      const int d =
          orb_distance(descriptor, centres_.data() + static_cast<std::size_t>(c) * kDescriptorBytes);
      if (d < best_d) {
        best_d = d;
        best = c;
      }
    }
    n = best;
    if (++depth == level && path_node) *path_node = n;
  }
  if (path_node && depth < level) *path_node = n;
  return nodes_[n].word;
}

WordId Vocabulary::word_of(const std::uint8_t* descriptor) const { return descend(descriptor, 0, nullptr); }

namespace {

void check_descriptors(const cv::Mat& d, const char* what) {
  if (d.empty()) return;
  if (d.type() != CV_8UC1 || d.cols != kDescriptorBytes)
    throw InputError(std::string(what) + ": descriptors must be N x 32 CV_8U, got " + std::to_string(d.rows) + " x " +
                     std::to_string(d.cols) + " of type " + std::to_string(d.type()));
}

}  // namespace

BowVector Vocabulary::transform(const cv::Mat& descriptors) const {
  DirectIndex unused;
  return transform(descriptors, 0, unused);
}

BowVector Vocabulary::transform(const cv::Mat& descriptors, int direct_level, DirectIndex& direct) const {
  if (empty()) throw InputError("Vocabulary::transform: the vocabulary is empty (not trained or loaded)");
  check_descriptors(descriptors, "Vocabulary::transform");
  direct.clear();
  std::vector<WordId> words;
  words.reserve(static_cast<std::size_t>(descriptors.rows));
  for (int i = 0; i < descriptors.rows; ++i) {
    NodeId at = 0;
    words.push_back(descend(descriptors.ptr<std::uint8_t>(i), direct_level, direct_level > 0 ? &at : nullptr));
    if (direct_level > 0) direct[at].push_back(i);
  }
  std::sort(words.begin(), words.end());
  BowVector v;
  double total = 0.0;
  for (std::size_t i = 0; i < words.size();) {
    std::size_t j = i;
    while (j < words.size() && words[j] == words[i]) ++j;
    const double w = static_cast<double>(j - i) * weights_[words[i]];
    if (w > 0.0) {
      v.entries.push_back({words[i], static_cast<float>(w)});
      total += w;
    }
    i = j;
  }
  if (total > 0.0)
    for (auto& e : v.entries) e.weight = static_cast<float>(e.weight / total);
  return v;
}

}  // namespace qdslam
