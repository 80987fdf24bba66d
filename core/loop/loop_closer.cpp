// Loop detection and correction (see loop_closer.hpp).
#include "core/loop/loop_closer.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/mapping/landmark_creation.hpp"

namespace qdslam {

LoopCloser::LoopCloser(const LoopConfig& config, const PinholeCamera& camera,
                       std::shared_ptr<const Vocabulary> vocabulary)
    : config_(config),
      camera_(camera),
      vocabulary_(std::move(vocabulary)),
      db_(vocabulary_ ? vocabulary_->num_words() : 0) {
  validate_config(config_);
  if (config_.enabled && (!vocabulary_ || vocabulary_->empty()))
    throw ConfigError("loop.enabled: loop closing needs a vocabulary (tracking.vocabulary is empty); set "
                      "loop.enabled: false or name a vocabulary");
}

const PlaceWords& LoopCloser::words(const Keyframe& kf) {
  auto it = words_.find(kf.id);
  if (it != words_.end()) return it->second;
  return words_.emplace(kf.id, place_words(*vocabulary_, *kf.frame)).first->second;
}

void LoopCloser::sync(const Map& map) {
  if (!have_map_ || map.id() != map_id_) {
    db_.clear();
    words_.clear();
    loop_edges_.clear();
    last_loop_ = kNoId;
    map_id_ = map.id();
    have_map_ = true;
  }
  for (auto it = words_.begin(); it != words_.end();) {
    if (map.keyframe(it->first)) {
      ++it;
    } else {
      db_.erase(it->first);
      it = words_.erase(it);
    }
  }
  std::erase_if(loop_edges_, [&](const auto& e) { return !map.keyframe(e.first) || !map.keyframe(e.second); });
}

LoopReport LoopCloser::process(Map& map, KeyframeId kf, const std::atomic<bool>* stop) {
  LoopReport report;
  report.keyframe = kf;
  if (!config_.enabled || !map.keyframe(kf)) return report;
  const double t0 = thread_cpu_ms();
  sync(map);
  // Keyframes the database has not seen (the initial map's, a loaded map's) join it first.
  for (const auto& [id, k] : map.keyframes())
    if (id != kf && !db_.contains(id)) db_.add(id, words(k).bow);
  const Keyframe& K = *map.keyframe(kf);
  const PlaceWords& wk = words(K);

  const bool cooling = last_loop_ != kNoId && kf < last_loop_ + static_cast<KeyframeId>(config_.min_keyframe_gap);
  if (static_cast<int>(map.keyframe_count()) >= config_.min_map_keyframes && !cooling && !wk.bow.empty()) {
    report.searched = true;
    // A candidate must resemble the new keyframe at least as much as its weakest close neighbour
    // does: the score that counts as "the same place" differs from scene to scene.
    const std::vector<KeyframeId> close_v = map.covisible(kf, 0, config_.exclude_covisible_weight);
    const std::set<KeyframeId> excluded(close_v.begin(), close_v.end());
    const std::vector<KeyframeId> neighbours = close_v.empty() ? map.covisible(kf, 5) : close_v;
    double min_score = neighbours.empty() ? 0.0 : 1.0;
    for (KeyframeId n : neighbours)
      if (const Keyframe* nk = map.keyframe(n)) min_score = std::min(min_score, bow_score(wk.bow, words(*nk).bow));
    std::vector<KeyframeId> candidates;
    for (const PlaceCandidate& c : db_.query(wk.bow, 50, min_score)) {
      if (static_cast<long>(c.id) + config_.min_keyframe_gap > static_cast<long>(kf) || excluded.count(c.id)) continue;
      candidates.push_back(c.id);
      if (static_cast<int>(candidates.size()) >= config_.candidates) break;
    }
    for (KeyframeId c : candidates) {
      ++report.candidates;
      PlaceMatch v;
      const bool ok = match_place(map, kf, words_.at(kf), map, c, words_.at(c), config_, camera_, v);
      report.bow_matches = std::max(report.bow_matches, v.bow_matches);
      report.sim3_inliers = std::max(report.sim3_inliers, v.inliers);
      report.loop_matches = std::max(report.loop_matches, v.loop_matches);
      if (!ok) continue;
      report.detect_ms = thread_cpu_ms() - t0;
      close(map, kf, c, v, report, stop);
      break;
    }
    if (!report.closed) {
      report.detect_ms = thread_cpu_ms() - t0;
      report.message = report.candidates == 0 ? "no loop candidate"
                                              : "no loop: " + std::to_string(report.candidates) +
                                                    " candidates failed verification (best: " +
                                                    std::to_string(report.bow_matches) + " descriptor matches, " +
                                                    std::to_string(report.sim3_inliers) + " Sim3 inliers, " +
                                                    std::to_string(report.loop_matches) + " loop matches)";
    }
  } else {
    report.detect_ms = thread_cpu_ms() - t0;
  }
  if (map.keyframe(kf)) db_.add(kf, words(*map.keyframe(kf)).bow);
  return report;
}

void LoopCloser::close(Map& map, KeyframeId kf, KeyframeId cand, const PlaceMatch& v, LoopReport& report,
                       const std::atomic<bool>* stop) {
  const double t0 = thread_cpu_ms();
  report.loop_keyframe = cand;
  report.frame_index = map.keyframe(kf)->frame->frame_index;
  report.loop_frame_index = map.keyframe(cand)->frame->frame_index;
  report.bow_matches = v.bow_matches;
  report.sim3_inliers = v.inliers;
  report.loop_matches = v.loop_matches;
  report.scale = v.S12.s;

  // The poses before anything moves: the relative motions the essential graph keeps. Closing adds
  // and erases no keyframe, so every keyframe has one.
  std::unordered_map<KeyframeId, Sim3> before;
  for (const auto& [id, k] : map.keyframes()) before.emplace(id, to_sim3(k.T_c_w()));

  // 1. Move the new keyframe's neighbourhood (not the old place's keyframes it already shares
  //    landmarks with) onto the old place by the loop's similarity.
  std::vector<KeyframeId> loop_side = map.covisible(cand, kPlaceNeighbours);
  loop_side.push_back(cand);
  const std::set<KeyframeId> loop_set(loop_side.begin(), loop_side.end());
  // Keyframes of the old place that tracking had already reconnected to are not moved either:
  // only those clearly younger than the candidate count as the drifted side.
  const KeyframeId young = cand + static_cast<KeyframeId>(config_.min_keyframe_gap / 2);
  std::vector<KeyframeId> current = {kf};
  for (KeyframeId n : map.covisible(kf))
    if (!loop_set.count(n) && n > young) current.push_back(n);
  const std::set<KeyframeId> current_set(current.begin(), current.end());

  const Sim3 S_kw_new = v.S12 * before.at(cand);
  const SE3d T_w_k = map.keyframe(kf)->T_w_c;
  std::unordered_map<KeyframeId, Sim3> corrected;  // S_c_w with the loop's scale, per moved keyframe
  for (KeyframeId n : current) corrected.emplace(n, to_sim3(map.keyframe(n)->T_c_w() * T_w_k) * S_kw_new);
  std::unordered_map<LandmarkId, KeyframeId> corrected_by;
  for (KeyframeId n : current) {
    const Keyframe* k = map.keyframe(n);
    const Sim3& S_old = before.at(n);
    const Sim3 S_new_inv = corrected.at(n).inverse();
    for (LandmarkId l : k->landmarks) {
      if (l == kNoId || corrected_by.count(l)) continue;
      Landmark* lm = map.landmark(l);
      if (!lm) continue;
      lm->p_w = S_new_inv * (S_old * lm->p_w);
      corrected_by.emplace(l, n);
    }
  }
  const Eigen::Vector3d old_centre = map.keyframe(kf)->center();
  for (KeyframeId n : current) map.keyframe(n)->T_w_c = to_se3(corrected.at(n)).inverse();
  report.corrected_keyframes = static_cast<int>(current.size());
  report.correction_m = (map.keyframe(kf)->center() - old_centre).norm();

  // Who each moved keyframe was connected to before the fusion: only connections it gains are
  // the loop's.
  std::unordered_map<KeyframeId, std::set<KeyframeId>> connected_before;
  for (KeyframeId n : current) {
    const std::vector<KeyframeId> c = map.covisible(n);
    connected_before.emplace(n, std::set<KeyframeId>(c.begin(), c.end()));
  }

  // 2. Fuse: the verified matches first (the old place's landmark is kept), then every landmark
  //    of the old place projected into the moved keyframes.
  int fused = fuse_place_matches(map, kf, v.matches, [&](LandmarkId mine) { corrected_by.erase(mine); });
  const std::vector<LandmarkId> old_landmarks = landmarks_of(map, loop_side);
  for (KeyframeId n : current) fused += fuse_into_keyframe(map, n, old_landmarks, camera_);
  for (auto it = corrected_by.begin(); it != corrected_by.end();)
    it = map.landmark(it->first) ? std::next(it) : corrected_by.erase(it);
  report.fused = fused;

  // The connections the fusion made between the two sides are the loop's edges.
  std::vector<std::pair<KeyframeId, KeyframeId>> new_edges;
  for (KeyframeId n : current) map.update_covisibility(n);
  for (KeyframeId n : loop_side) map.update_covisibility(n);
  for (KeyframeId n : current)
    for (KeyframeId m : map.covisible(n))
      if (!current_set.count(m) && !connected_before.at(n).count(m)) new_edges.emplace_back(n, m);

  // 3. The essential graph: spanning tree, strong covisibility, earlier loops (all measured before
  //    the correction) and this loop's edges (measured after it).
  std::unordered_map<KeyframeId, Sim3> S;
  for (const auto& [id, S_before] : before) {
    auto c = corrected.find(id);
    S.emplace(id, c != corrected.end() ? c->second : S_before);
  }
  std::vector<PoseGraphEdge> edges;
  std::set<std::pair<KeyframeId, KeyframeId>> have;
  auto key = [](KeyframeId a, KeyframeId b) { return std::make_pair(std::min(a, b), std::max(a, b)); };
  auto add_measured_before = [&](KeyframeId a, KeyframeId b) {
    if (a == b || !have.insert(key(a, b)).second) return;
    edges.push_back({a, b, before.at(a) * before.at(b).inverse()});
  };
  for (const auto& [a, b] : new_edges) {
    if (!have.insert(key(a, b)).second) continue;
    edges.push_back({a, b, S.at(a) * S.at(b).inverse()});
  }
  for (const auto& [id, k] : map.keyframes()) {
    if (k.parent != kNoId) add_measured_before(id, k.parent);
    for (KeyframeId n : map.covisible(id, 0, config_.pose_graph_covisibility))
      if (n < id) add_measured_before(id, n);
  }
  for (const auto& [a, b] : loop_edges_) add_measured_before(a, b);
  report.graph = optimise_pose_graph(S, edges, {cand}, config_.pose_graph_iterations);
  for (const auto& [a, b] : new_edges) loop_edges_.insert(key(a, b));

  if (report.graph.ok) {
    // Landmarks follow a keyframe in whose camera their position was right before the graph
    // moved it: the one that moved them in step 1 (its corrected pose), else their reference
    // keyframe, else their first observer (its pose before the loop).
    for (const auto& [id, lm] : map.landmarks()) {
      KeyframeId r = kNoId;
      const Sim3* pre = nullptr;
      if (auto c = corrected_by.find(id); c != corrected_by.end() && corrected.count(c->second)) {
        r = c->second;
        pre = &corrected.at(r);
      } else {
        r = map.keyframe(lm.reference) ? lm.reference
                                        : (lm.observations.empty() ? kNoId : lm.observations.begin()->first);
        if (r != kNoId) pre = &before.at(r);
      }
      if (!pre) continue;
      map.landmark(id)->p_w = S.at(r).inverse() * (*pre * lm.p_w);
    }
    for (auto& [id, Sv] : S) map.keyframe(id)->T_w_c = to_se3(Sv).inverse();
  }
  report.correct_ms = thread_cpu_ms() - t0;

  // 4. A bounded global bundle adjustment refines what the pose graph could only spread. When it
  //    ran, it refreshed every landmark's appearance and the covisibility of the keyframes it
  //    thinned; otherwise the moved landmarks' normals and distance ranges are refreshed here.
  const double t1 = thread_cpu_ms();
  report.ba = bounded_global_ba(map, camera_, defer_ba_ ? 0 : config_.global_ba_iterations, stop);
  report.ba_deferred = defer_ba_ && config_.global_ba_iterations > 0;
  report.ba_ms = thread_cpu_ms() - t1;
  report.closed = true;
  last_loop_ = kf;
  ++loops_closed_;
  report.message = "loop closed: keyframe " + std::to_string(kf) + " at keyframe " + std::to_string(cand) + " (" +
                   std::to_string(v.loop_matches) + " matches, scale " + std::to_string(v.S12.s) + ", moved " +
                   std::to_string(report.correction_m) + "), " + std::to_string(fused) + " landmarks fused, " +
                   std::to_string(report.graph.edges) + " graph edges";
}

}  // namespace qdslam
