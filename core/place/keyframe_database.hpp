// The keyframe database for place recognition: an inverted index from each vocabulary word to the
// keyframes holding it, so that a query scores only keyframes sharing at least one word with it.
#pragma once

#include <cstdint>
#include <shared_mutex>
#include <unordered_map>
#include <vector>

#include "core/place/bow_vector.hpp"

namespace qdslam {

using KeyframeId = std::uint32_t;  // the map's keyframe id (core/map/frame_data.hpp declares the same)

struct PlaceCandidate {
  KeyframeId id = 0;
  double score = 0.0;    // bow_score(query, keyframe), in [0, 1]
  int common_words = 0;  // words the query and the keyframe share
};

// Thread-safe: add() and erase() take an exclusive lock, query() and the accessors a shared one,
// so tracking may query while local mapping adds or culls keyframes.
class KeyframeDatabase {
 public:
  // num_words: Vocabulary::num_words() of the vocabulary the vectors come from.
  explicit KeyframeDatabase(std::size_t num_words);

  // Adds a keyframe, replacing the vector of one already present with the same id. Throws
  // InputError for a word id outside the vocabulary.
  void add(KeyframeId id, const BowVector& bow);
  // Returns false when the id was not in the database.
  bool erase(KeyframeId id);
  void clear();

  // Keyframes sharing at least one word with `bow` whose score is at least `min_score`, best first
  // (ties by ascending id), at most `max_results` of them.
  std::vector<PlaceCandidate> query(const BowVector& bow, std::size_t max_results, double min_score = 0.0) const;

  std::size_t size() const;
  bool contains(KeyframeId id) const;
  std::size_t num_words() const { return index_.size(); }

 private:
  // Postings name a dense slot rather than the keyframe id, so that a query accumulates scores in
  // a plain array (an id-keyed hash map made queries twice as slow); erased slots are reused.
  struct Posting {
    std::uint32_t slot;
    float weight;
  };
  struct Entry {
    std::uint32_t slot;
    BowVector bow;  // to find the keyframe's postings on erase
  };
  void remove_postings(const Entry& e);

  mutable std::shared_mutex mutex_;
  std::vector<std::vector<Posting>> index_;  // per word
  std::unordered_map<KeyframeId, Entry> entries_;
  std::vector<KeyframeId> slot_ids_;  // per slot; slots in free_slots_ hold a stale id
  std::vector<std::uint32_t> free_slots_;
};

}  // namespace qdslam
