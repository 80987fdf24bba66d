// A vocabulary of binary visual words for place recognition: a hierarchical k-medians tree over
// 32-byte ORB descriptors (Hamming space; majority-bit centres, k-means++ seeding from a fixed
// seed so that training is deterministic), whose leaves are the words, each with an IDF weight.
// Stored in a small versioned binary file (.qdvoc; docs/place_recognition.md has the layout).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <span>
#include <string>
#include <vector>

#include "core/place/bow_vector.hpp"

namespace qdslam {

inline constexpr int kDescriptorBytes = 32;  // ORB rBRIEF: 256 bits

struct VocabularyParams {
  // 8^5 = 32768 words at most: the shipped vocabulary's shape (docs/place_recognition.md; k=10,
  // L=4 recognised fewer frames of a real sequence, and k^L beyond ~2^15 outgrows a 2 MB file).
  int branching = 8;        // k: children per node
  int levels = 5;           // L: depth of the leaves below the root (k^L words at most)
  std::uint64_t seed = 1;   // k-means++ seeding
  int max_iterations = 10;  // k-medians iterations per node (stops earlier once assignments settle)

  // Throws ConfigError (key, value, allowed range) when a value is out of range or k^L exceeds
  // 2^24 words.
  void check() const;
};

// Called after each tree level is clustered: its depth, how many nodes it has and the seconds so far.
using VocabularyProgress = std::function<void(int level, std::size_t nodes, double seconds)>;

class Vocabulary {
 public:
  static constexpr std::uint32_t kNoWord = 0xffffffffu;

  // Node of the tree; children are contiguous, after their parent (breadth-first order).
  struct Node {
    std::uint32_t first_child = 0;
    std::uint32_t num_children = 0;
    std::uint32_t word = kNoWord;  // leaves only
  };

  Vocabulary() = default;  // empty: no words; transform() throws

  // Trains on the descriptors of a set of images (one N x 32 CV_8U matrix per image; IDF counts
  // images). Deterministic for the same descriptors, order and params. Throws ConfigError for
  // invalid params and InputError for a wrongly typed matrix or no descriptors at all.
  static Vocabulary train(const std::vector<cv::Mat>& descriptors_per_image, const VocabularyParams& params,
                          const VocabularyProgress& progress = {});

  // Throws IoError naming the file when it cannot be read or written, or (load) is truncated,
  // has the wrong magic, an unsupported version, a bad checksum or an inconsistent tree.
  static Vocabulary load(const std::filesystem::path& file);
  void save(const std::filesystem::path& file) const;
  // The file contents, and parsing them (`name` is used in error messages).
  std::vector<std::uint8_t> serialize() const;
  static Vocabulary deserialize(std::span<const std::uint8_t> bytes, const std::string& name);

  bool empty() const { return weights_.empty(); }
  int branching() const { return branching_; }
  int levels() const { return levels_; }
  std::size_t num_words() const { return weights_.size(); }
  std::size_t num_nodes() const { return nodes_.size(); }
  const std::vector<Node>& nodes() const { return nodes_; }
  std::span<const std::uint8_t> centre(NodeId node) const {
    return {centres_.data() + static_cast<std::size_t>(node) * kDescriptorBytes, kDescriptorBytes};
  }
  float word_weight(WordId word) const { return weights_.at(word); }

  // The leaf a descriptor descends to (nearest child centre at each level).
  WordId word_of(const std::uint8_t* descriptor) const;

  // descriptors: N x 32 CV_8U (N may be 0). Throws InputError for another type or width, or when
  // the vocabulary is empty.
  BowVector transform(const cv::Mat& descriptors) const;
  // The same, and the direct index: each feature under its ancestor at `direct_level` (1 = a
  // child of the root .. levels() = the words; a leaf shallower than that stands for itself).
  BowVector transform(const cv::Mat& descriptors, int direct_level, DirectIndex& direct) const;

 private:
  // Descends from the root; `path_node` receives the node at depth `level` (if level > 0).
  WordId descend(const std::uint8_t* descriptor, int level, NodeId* path_node) const;
  void validate(const std::string& name) const;

  int branching_ = 0;
  int levels_ = 0;
  std::vector<Node> nodes_;
  std::vector<std::uint8_t> centres_;  // num_nodes x 32 (the root's is zero and unused)
  std::vector<float> weights_;         // per word: idf = ln(training images / images containing the word)
};

// Where a vocabulary setting points: "shipped" is the project's config/orb_vocabulary.qdvoc,
// installed (share/qdslam/config) or in the source tree, in that order; anything else is a path.
// Throws IoError naming `key` when "shipped" finds neither copy.
std::filesystem::path resolve_vocabulary(const std::string& setting, const std::string& key);

// Vocabulary::load, once per process and file: the stages that rank places (relocalisation,
// loop closing) share one copy while any of them holds it.
std::shared_ptr<const Vocabulary> load_shared_vocabulary(const std::filesystem::path& file);

}  // namespace qdslam
