// Map merging (see map_merger.hpp).
#include "core/loop/map_merger.hpp"

#include <algorithm>
#include <set>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/mapping/landmark_creation.hpp"

namespace qdslam {
namespace {

// Candidates per atlas map and keyframe taken from its database before verification.
constexpr std::size_t kQueryResults = 20;

}  // namespace

MapMerger::MapMerger(const LoopConfig& config, const PinholeCamera& camera,
                     std::shared_ptr<const Vocabulary> vocabulary)
    : config_(config), camera_(camera), vocabulary_(std::move(vocabulary)) {
  validate_config(config_);
  if (!vocabulary_ || vocabulary_->empty())
    throw ConfigError("loop.merge_maps: merging maps needs a vocabulary (tracking.vocabulary is empty)");
}

MapMerger::Places& MapMerger::places_of(const Map& map) {
  auto it = places_.find(map.id());
  if (it != places_.end()) return *it->second;
  auto p = std::make_unique<Places>(vocabulary_->num_words());
  for (const auto& [id, k] : map.keyframes()) {
    auto& w = p->words.emplace(id, place_words(*vocabulary_, *k.frame)).first->second;
    p->db.add(id, w.bow);
  }
  return *places_.emplace(map.id(), std::move(p)).first->second;
}

MergeReport MapMerger::process(Map& active, KeyframeId kf, const std::vector<std::shared_ptr<Map>>& atlas,
                               const std::atomic<bool>* stop) {
  MergeReport report;
  report.keyframe = kf;
  report.active_map = active.id();
  // Place data of maps that left the atlas (merged, or dropped as the oldest) goes too.
  std::erase_if(places_, [&](const auto& e) {
    return std::none_of(atlas.begin(), atlas.end(), [&](const auto& m) { return m->id() == e.first; });
  });
  const Keyframe* K = active.keyframe(kf);
  if (atlas.empty() || !K) return report;
  const double t0 = thread_cpu_ms();
  if (active_id_ != active.id()) {
    active_bow_.clear();
    active_id_ = active.id();
  }
  std::erase_if(active_bow_, [&](const auto& e) { return !active.keyframe(e.first); });
  const PlaceWords wk = place_words(*vocabulary_, *K->frame);
  active_bow_[kf] = wk.bow;
  if (wk.bow.empty()) return report;
  report.searched = true;
  // A candidate must resemble the keyframe at least as much as its weakest close neighbour in the
  // active map does (loop closing's rule: what score means "the same place" differs by scene).
  const std::vector<KeyframeId> close_v = active.covisible(kf, 0, config_.exclude_covisible_weight);
  const std::vector<KeyframeId> neighbours = close_v.empty() ? active.covisible(kf, 5) : close_v;
  double min_score = neighbours.empty() ? 0.0 : 1.0;
  for (KeyframeId n : neighbours) {
    auto it = active_bow_.find(n);
    if (it == active_bow_.end())
      it = active_bow_.emplace(n, vocabulary_->transform(active.keyframe(n)->frame->descriptors)).first;
    min_score = std::min(min_score, bow_score(wk.bow, it->second));
  }
  // Newest atlas map first: the place tracking just left is the likeliest to come back.
  for (auto m = atlas.rbegin(); m != atlas.rend() && !report.merged; ++m) {
    const Map& other = **m;
    Places& places = places_of(other);
    int tried = 0;
    for (const PlaceCandidate& c : places.db.query(wk.bow, kQueryResults, min_score)) {
      if (tried >= config_.candidates) break;
      ++tried;
      ++report.candidates;
      PlaceMatch v;
      const bool ok = match_place(active, kf, wk, other, c.id, places.words.at(c.id), config_, camera_, v);
      report.bow_matches = std::max(report.bow_matches, v.bow_matches);
      report.sim3_inliers = std::max(report.sim3_inliers, v.inliers);
      report.place_matches = std::max(report.place_matches, v.loop_matches);
      if (!ok) continue;
      report.detect_ms = thread_cpu_ms() - t0;
      merge(active, kf, other, c.id, v, report, stop);
      break;
    }
  }
  if (!report.merged) {
    report.detect_ms = thread_cpu_ms() - t0;
    report.message = report.candidates == 0
                         ? "no place of the atlas maps"
                         : "no merge: " + std::to_string(report.candidates) +
                               " candidates failed verification (best: " + std::to_string(report.bow_matches) +
                               " descriptor matches, " + std::to_string(report.sim3_inliers) + " Sim3 inliers, " +
                               std::to_string(report.place_matches) + " place matches)";
  }
  return report;
}

void MapMerger::merge(Map& active, KeyframeId kf, const Map& other, KeyframeId cand, const PlaceMatch& v,
                      MergeReport& report, const std::atomic<bool>* stop) {
  const double t0 = thread_cpu_ms();
  report.merged = true;
  report.merged_map = other.id();
  report.match_keyframe = cand;
  report.frame_index = active.keyframe(kf)->frame->frame_index;
  report.match_frame_index = other.keyframe(cand)->frame->frame_index;
  report.bow_matches = v.bow_matches;
  report.sim3_inliers = v.inliers;
  report.place_matches = v.loop_matches;
  report.scale = v.S12.s;

  // The other map's world into the active one's: a point of it, seen from the candidate, is
  // where the Sim3 puts it in the new keyframe's camera, which the active map places in its world.
  const Sim3 G = to_sim3(active.keyframe(kf)->T_w_c) * v.S12 * to_sim3(other.keyframe(cand)->T_c_w());
  const Sim3 G_inv = G.inverse();

  // 1. Its keyframes, then its landmarks and their observations, under new ids.
  MapMerge record;
  record.from_map = other.id();
  record.scale = G.s;
  std::unordered_map<KeyframeId, KeyframeId> kf_id;
  for (const auto& [id, k] : other.keyframes()) {
    const SE3d T_c_w = to_se3(to_sim3(k.T_c_w()) * G_inv);
    const KeyframeId n = active.add_keyframe(k.frame, T_c_w.inverse());
    kf_id.emplace(id, n);
    record.keyframes.emplace_back(id, n);
  }
  std::unordered_map<LandmarkId, LandmarkId> lm_id;
  for (const auto& [id, lm] : other.landmarks()) {
    const auto ref = kf_id.find(lm.reference);
    const LandmarkId n = active.add_landmark(G * lm.p_w, ref != kf_id.end() ? ref->second : kNoId);
    Landmark* to = active.landmark(n);
    to->descriptor = lm.descriptor.clone();
    to->normal = G.R * lm.normal;
    to->min_distance = lm.min_distance * G.s;
    to->max_distance = lm.max_distance * G.s;
    to->visible = lm.visible;
    to->found = lm.found;
    to->created_at_keyframe = 0;  // not recent: the recent-landmark culling is for new triangulations
    lm_id.emplace(id, n);
    for (const auto& [okf, kp] : lm.observations) active.add_observation(n, kf_id.at(okf), kp);
  }
  for (const auto& [id, n] : kf_id) active.update_covisibility(n);
  report.keyframes_added = static_cast<int>(kf_id.size());
  report.landmarks_added = static_cast<int>(lm_id.size());

  // 2. Fuse: the verified matches (the merged map's landmark is kept, as loop closing keeps the old
  //    place's), then the candidate's neighbourhood projected into the new keyframe's.
  std::vector<LandmarkId> theirs(v.matches.size(), kNoId);
  for (std::size_t i = 0; i < v.matches.size(); ++i)
    if (const auto it = lm_id.find(v.matches[i]); v.matches[i] != kNoId && it != lm_id.end()) theirs[i] = it->second;
  int fused = fuse_place_matches(active, kf, theirs);
  std::vector<KeyframeId> their_side = active.covisible(kf_id.at(cand), kPlaceNeighbours);
  their_side.push_back(kf_id.at(cand));
  const std::set<KeyframeId> their_set(their_side.begin(), their_side.end());
  const std::vector<LandmarkId> their_landmarks = landmarks_of(active, their_side);
  std::vector<KeyframeId> my_side = {kf};
  for (KeyframeId n : active.covisible(kf, kPlaceNeighbours))
    if (!their_set.count(n)) my_side.push_back(n);
  for (KeyframeId n : my_side) fused += fuse_into_keyframe(active, n, their_landmarks, camera_);
  for (KeyframeId n : my_side) active.update_covisibility(n);
  for (KeyframeId n : their_side) active.update_covisibility(n);
  report.fused = fused;
  active.record_merge(std::move(record));
  report.merge_ms = thread_cpu_ms() - t0;

  // 3. Welding BA: the new keyframe and its neighbours, which now include the merged map's side of
  //    the seam; then a bounded global BA spreads what the seam moved (cut short by `stop`).
  const double t1 = thread_cpu_ms();
  BundleAdjustmentOptions local;
  local.iterations = 10;
  local.window_keyframes = 2 * static_cast<int>(kPlaceNeighbours);
  report.welding_ba = local_bundle_adjustment(active, kf, camera_, local, stop);
  report.global_ba = bounded_global_ba(active, camera_, defer_ba_ ? 0 : config_.global_ba_iterations, stop);
  report.ba_deferred = defer_ba_ && config_.global_ba_iterations > 0;
  report.ba_ms = thread_cpu_ms() - t1;
  ++merged_;
  report.message = "map " + std::to_string(other.id()) + " merged: keyframe " + std::to_string(kf) + " (frame " +
                   std::to_string(report.frame_index) + ") at its keyframe " + std::to_string(cand) + " (frame " +
                   std::to_string(report.match_frame_index) + "), " + std::to_string(v.loop_matches) +
                   " matches, scale " + std::to_string(v.S12.s) + "; " + std::to_string(report.keyframes_added) +
                   " keyframes and " + std::to_string(report.landmarks_added) + " landmarks added, " +
                   std::to_string(fused) + " fused";
}

}  // namespace qdslam
