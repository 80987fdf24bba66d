// Inverted-index queries: accumulating sum(min(q_w, k_w)) over the postings of the query's words
// gives each keyframe sharing a word its exact L1 score (bow_vector.hpp) without visiting the others.
#include "core/place/keyframe_database.hpp"

#include <algorithm>
#include <mutex>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {

KeyframeDatabase::KeyframeDatabase(std::size_t num_words) : index_(num_words) {}

void KeyframeDatabase::remove_postings(const Entry& e) {
  for (const BowEntry& w : e.bow.entries)
    std::erase_if(index_[w.word], [slot = e.slot](const Posting& p) { return p.slot == slot; });
}

void KeyframeDatabase::add(KeyframeId id, const BowVector& bow) {
  for (const BowEntry& e : bow.entries)
    if (e.word >= index_.size())
      throw InputError("KeyframeDatabase::add: keyframe " + std::to_string(id) + " has word " + std::to_string(e.word) +
                       ", the vocabulary has " + std::to_string(index_.size()));
  std::unique_lock lock(mutex_);
  auto it = entries_.find(id);
  if (it != entries_.end()) {
    remove_postings(it->second);
    it->second.bow = bow;
  } else {
    std::uint32_t slot;
    if (!free_slots_.empty()) {
      slot = free_slots_.back();
      free_slots_.pop_back();
      slot_ids_[slot] = id;
    } else {
      slot = static_cast<std::uint32_t>(slot_ids_.size());
      slot_ids_.push_back(id);
    }
    it = entries_.emplace(id, Entry{slot, bow}).first;
  }
  for (const BowEntry& e : bow.entries) index_[e.word].push_back({it->second.slot, e.weight});
}

bool KeyframeDatabase::erase(KeyframeId id) {
  std::unique_lock lock(mutex_);
  auto it = entries_.find(id);
  if (it == entries_.end()) return false;
  remove_postings(it->second);
  free_slots_.push_back(it->second.slot);
  entries_.erase(it);
  return true;
}

void KeyframeDatabase::clear() {
  std::unique_lock lock(mutex_);
  for (auto& postings : index_) postings.clear();
  entries_.clear();
  slot_ids_.clear();
  free_slots_.clear();
}

std::vector<PlaceCandidate> KeyframeDatabase::query(const BowVector& bow, std::size_t max_results,
                                                    double min_score) const {
  std::shared_lock lock(mutex_);
  std::vector<float> score(slot_ids_.size(), 0.0f);
  std::vector<int> common(slot_ids_.size(), 0);
  std::vector<std::uint32_t> touched;
  for (const BowEntry& e : bow.entries) {
    if (e.word >= index_.size()) continue;
    for (const Posting& p : index_[e.word]) {
      if (common[p.slot]++ == 0) touched.push_back(p.slot);
      score[p.slot] += std::min(e.weight, p.weight);
    }
  }
  std::vector<PlaceCandidate> out;
  out.reserve(touched.size());
  for (const std::uint32_t slot : touched) {
    const double s = std::clamp(static_cast<double>(score[slot]), 0.0, 1.0);
    if (s >= min_score) out.push_back({slot_ids_[slot], s, common[slot]});
  }
  lock.unlock();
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
  return entries_.size();
}

bool KeyframeDatabase::contains(KeyframeId id) const {
  std::shared_lock lock(mutex_);
  return entries_.count(id) > 0;
}

}  // namespace qdslam
