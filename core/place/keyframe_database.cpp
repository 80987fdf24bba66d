// Inverted-index queries: accumulating sum(min(q_w, k_w)) over the postings of the query's words
// gives each keyframe sharing a word its exact L1 score (bow_vector.hpp) without visiting the others.
#include "core/place/keyframe_database.hpp"

#include <algorithm>
#include <mutex>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {

KeyframeDatabase::KeyframeDatabase(std::size_t num_words) : index_(num_words) {}

void KeyframeDatabase::add(KeyframeId id, const BowVector& bow) {
  for (const BowEntry& e : bow.entries)
    if (e.word >= index_.size())
      throw InputError("KeyframeDatabase::add: keyframe " + std::to_string(id) + " has word " + std::to_string(e.word) +
                       ", the vocabulary has " + std::to_string(index_.size()));
  std::unique_lock lock(mutex_);
  auto it = vectors_.find(id);
  if (it != vectors_.end()) {
    for (const BowEntry& e : it->second.entries)
      std::erase_if(index_[e.word], [id](const Posting& p) { return p.id == id; });
    it->second = bow;
  } else {
    vectors_.emplace(id, bow);
  }
  for (const BowEntry& e : bow.entries) index_[e.word].push_back({id, e.weight});
}

bool KeyframeDatabase::erase(KeyframeId id) {
  std::unique_lock lock(mutex_);
  auto it = vectors_.find(id);
  if (it == vectors_.end()) return false;
  for (const BowEntry& e : it->second.entries)
    std::erase_if(index_[e.word], [id](const Posting& p) { return p.id == id; });
  vectors_.erase(it);
  return true;
}

void KeyframeDatabase::clear() {
  std::unique_lock lock(mutex_);
  for (auto& postings : index_) postings.clear();
  vectors_.clear();
}

std::vector<PlaceCandidate> KeyframeDatabase::query(const BowVector& bow, std::size_t max_results,
                                                    double min_score) const {
  std::shared_lock lock(mutex_);
  std::unordered_map<KeyframeId, PlaceCandidate> acc;
  for (const BowEntry& e : bow.entries) {
    if (e.word >= index_.size()) continue;
    for (const Posting& p : index_[e.word]) {
      PlaceCandidate& c = acc[p.id];
      c.id = p.id;
      c.score += std::min(e.weight, p.weight);
      ++c.common_words;
    }
  }
  lock.unlock();
  std::vector<PlaceCandidate> out;
  out.reserve(acc.size());
  for (auto& [id, c] : acc) {
    c.score = std::clamp(c.score, 0.0, 1.0);
    if (c.score >= min_score) out.push_back(c);
  }
  auto better = [](const PlaceCandidate& a, const PlaceCandidate& b) {
    return a.score != b.score ? a.score > b.score : a.id < b.id;
  };
  if (out.size() > max_results) {
    std::partial_sort(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(max_results), out.end(), better);
    out.resize(max_results);
  } else {
    std::sort(out.begin(), out.end(), better);
  }
  return out;
}

std::size_t KeyframeDatabase::size() const {
  std::shared_lock lock(mutex_);
  return vectors_.size();
}

bool KeyframeDatabase::contains(KeyframeId id) const {
  std::shared_lock lock(mutex_);
  return vectors_.count(id) > 0;
}

}  // namespace qdslam
