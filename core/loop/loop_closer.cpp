// Loop detection and correction (see loop_closer.hpp).
#include "core/loop/loop_closer.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/features/matching.hpp"
#include "core/loop/sim3_solver.hpp"
#include "core/mapping/landmark_creation.hpp"

namespace qdslam {
namespace {

// Features are compared only under the same vocabulary node this many levels above the words:
// on a 5-level tree level 3 holds 512 nodes, a handful of features of a frame each.
constexpr int kDirectLevelsAboveWords = 2;
constexpr int kMaxDescriptorDistance = 50;  // Hamming, as local mapping's fusion
constexpr double kMatchRatio = 0.75;        // best / second best among the features of a node
constexpr int kLoopNeighbours = 10;         // covisible keyframes of the candidate searched for more matches
constexpr double kGuidedChi2 = 9.21;

Sim3 to_sim3(const SE3d& T) { return {1.0, T.linear(), T.translation()}; }

// The rigid camera pose of a similarity world -> camera: same orientation, translation in the
// world's scale.
SE3d to_se3(const Sim3& S) {
  SE3d T = SE3d::Identity();
  T.linear() = S.R;
  T.translation() = S.t / S.s;
  return T;
}

std::vector<LandmarkId> landmarks_of(const Map& map, const std::vector<KeyframeId>& keyframes) {
  std::vector<LandmarkId> out;
  std::set<LandmarkId> seen;
  for (KeyframeId id : keyframes)
    if (const Keyframe* k = map.keyframe(id))
      for (LandmarkId l : k->landmarks)
        if (l != kNoId && map.landmark(l) && seen.insert(l).second) out.push_back(l);
  return out;
}

}  // namespace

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

const LoopCloser::Words& LoopCloser::words(const Keyframe& kf) {
  auto it = words_.find(kf.id);
  if (it != words_.end()) return it->second;
  Words w;
  const int level = std::max(1, vocabulary_->levels() - kDirectLevelsAboveWords);
  w.bow = vocabulary_->transform(kf.frame->descriptors, level, w.direct);
  return words_.emplace(kf.id, std::move(w)).first->second;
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
  const Words& wk = words(K);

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
      Verified v;
      if (!verify(map, kf, c, v, report)) continue;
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

bool LoopCloser::verify(const Map& map, KeyframeId kf, KeyframeId cand, Verified& out, LoopReport& report) const {
  const Keyframe* K = map.keyframe(kf);
  const Keyframe* C = map.keyframe(cand);
  if (!K || !C) return false;
  const Words& wk = words_.at(kf);
  const Words& wc = words_.at(cand);
  const FrameData& fk = *K->frame;
  const FrameData& fc = *C->frame;

  // Descriptor matches between landmark-bearing keypoints under the same vocabulary node.
  std::vector<FeatureMatch> matches;
  std::vector<int> best_for_train(fc.size(), -1);
  for (auto ik = wk.direct.begin(), ic = wc.direct.begin(); ik != wk.direct.end() && ic != wc.direct.end();) {
    if (ik->first < ic->first) {
      ++ik;
      continue;
    }
    if (ic->first < ik->first) {
      ++ic;
      continue;
    }
    for (int i : ik->second) {
      const LandmarkId li = K->landmarks[static_cast<std::size_t>(i)];
      if (li == kNoId || !map.landmark(li)) continue;
      BestTwo b;
      for (int j : ic->second) {
        const LandmarkId lj = C->landmarks[static_cast<std::size_t>(j)];
        if (lj == kNoId || !map.landmark(lj)) continue;
        b.add(orb_distance(fk.descriptors, i, fc.descriptors, j), j);
      }
      const int best = b.best, best_j = b.index;
      if (!b.found() || best > kMaxDescriptorDistance || best >= kMatchRatio * b.second) continue;
      int& slot = best_for_train[static_cast<std::size_t>(best_j)];
      if (slot >= 0 && matches[static_cast<std::size_t>(slot)].distance <= best) continue;
      if (slot >= 0) {
        matches[static_cast<std::size_t>(slot)] = {i, best_j, best};
      } else {
        slot = static_cast<int>(matches.size());
        matches.push_back({i, best_j, best});
      }
    }
    ++ik;
    ++ic;
  }
  filter_by_orientation(matches, fk.keypoints, fc.keypoints);

  const SE3d T_kw = K->T_c_w(), T_cw = C->T_c_w();
  std::vector<Sim3Pair> pairs;
  std::vector<FeatureMatch> used;
  for (const FeatureMatch& m : matches) {
    const LandmarkId li = K->landmarks[static_cast<std::size_t>(m.query)];
    const LandmarkId lj = C->landmarks[static_cast<std::size_t>(m.train)];
    if (li == lj) continue;  // already one landmark: no evidence about the drift
    Sim3Pair p;
    p.p1 = T_kw * map.landmark(li)->p_w;
    p.p2 = T_cw * map.landmark(lj)->p_w;
    p.xn1 = fk.normalized[static_cast<std::size_t>(m.query)];
    p.xn2 = fc.normalized[static_cast<std::size_t>(m.train)];
    if (!p.xn1.allFinite() || !p.xn2.allFinite()) continue;
    p.sigma2_1 = fk.sigma2(static_cast<std::size_t>(m.query));
    p.sigma2_2 = fc.sigma2(static_cast<std::size_t>(m.train));
    pairs.push_back(p);
    used.push_back(m);
  }
  out.bow_matches = static_cast<int>(pairs.size());
  report.bow_matches = std::max(report.bow_matches, out.bow_matches);
  if (out.bow_matches < config_.min_bow_matches) return false;

  Sim3Options so;
  so.iterations = config_.ransac_iterations;
  so.min_inliers = config_.min_sim3_inliers;
  so.fx = camera_.intrinsics().fx;
  so.fy = camera_.intrinsics().fy;
  so.seed = config_.ransac_seed + kf;
  const Sim3Result sim3 = estimate_sim3(pairs, so);
  out.inliers = static_cast<int>(sim3.inliers.size());
  report.sim3_inliers = std::max(report.sim3_inliers, out.inliers);
  if (!sim3.ok) return false;
  out.S12 = sim3.S12;

  // Guided search: the candidate's neighbourhood's landmarks, carried into the new keyframe by
  // the Sim3, matched by projection. Many matches there mean a whole place agrees, not a few points.
  out.matches.assign(fk.size(), kNoId);
  std::vector<int> best_dist(fk.size(), std::numeric_limits<int>::max());
  for (int i : sim3.inliers) {
    const FeatureMatch& m = used[static_cast<std::size_t>(i)];
    out.matches[static_cast<std::size_t>(m.query)] = C->landmarks[static_cast<std::size_t>(m.train)];
    best_dist[static_cast<std::size_t>(m.query)] = -1;  // a verified inlier is never replaced
  }
  std::vector<KeyframeId> loop_side = map.covisible(cand, kLoopNeighbours);
  loop_side.push_back(cand);
  const auto& Kin = camera_.intrinsics();
  const int levels = static_cast<int>(fk.level_scales.size());
  const double log_scale = std::log(fk.level_ratio());
  std::vector<int> near;
  for (LandmarkId l : landmarks_of(map, loop_side)) {
    const Landmark* lm = map.landmark(l);
    if (lm->descriptor.empty()) continue;
    const Eigen::Vector3d p1 = out.S12 * (T_cw * lm->p_w);
    if (!(p1.z() > 0)) continue;
    const auto px = camera_.project(p1);
    if (!px || !camera_.in_image(*px)) continue;
    // The landmark's distance range is in the old place's scale; so is p1 / s.
    const double dist = p1.norm() / out.S12.s;
    if (lm->max_distance > 0 && (dist < 0.8 * lm->min_distance || dist > 1.2 * lm->max_distance)) continue;
    int level = lm->max_distance > 0 ? static_cast<int>(std::ceil(std::log(lm->max_distance / dist) / log_scale)) : 0;
    level = std::clamp(level, 0, levels - 1);
    const double radius = 3.0 * fk.level_scales[static_cast<std::size_t>(level)];
    fk.grid.query({static_cast<float>(px->x()), static_cast<float>(px->y())}, static_cast<float>(radius),
                  std::max(0, level - 1), std::min(levels - 1, level + 1), near);
    int best = kMaxDescriptorDistance + 1, best_k = -1;
    for (int k : near) {
      const auto uk = static_cast<std::size_t>(k);
      const Eigen::Vector2d& xn = fk.normalized[uk];
      if (!xn.allFinite()) continue;
      const double ex = (p1.x() / p1.z() - xn.x()) * Kin.fx, ey = (p1.y() / p1.z() - xn.y()) * Kin.fy;
      if (ex * ex + ey * ey > kGuidedChi2 * fk.sigma2(uk)) continue;
      const int d = orb_distance(lm->descriptor.ptr<std::uint8_t>(), fk.descriptors.ptr<std::uint8_t>(k));
      if (d < best) {
        best = d;
        best_k = k;
      }
    }
    if (best_k < 0) continue;
    const auto uk = static_cast<std::size_t>(best_k);
    if (best < best_dist[uk]) {
      best_dist[uk] = best;
      out.matches[uk] = l;
    }
  }
  out.loop_matches = static_cast<int>(
      std::count_if(out.matches.begin(), out.matches.end(), [](LandmarkId l) { return l != kNoId; }));
  report.loop_matches = std::max(report.loop_matches, out.loop_matches);
  return out.loop_matches >= config_.min_loop_matches;
}

void LoopCloser::close(Map& map, KeyframeId kf, KeyframeId cand, const Verified& v, LoopReport& report,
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
  std::vector<KeyframeId> loop_side = map.covisible(cand, kLoopNeighbours);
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
  int fused = 0;
  for (std::size_t i = 0; i < v.matches.size(); ++i) {
    const LandmarkId old_lm = v.matches[i];
    if (old_lm == kNoId || !map.landmark(old_lm)) continue;
    const LandmarkId mine = map.keyframe(kf)->landmarks[i];
    if (mine == old_lm) continue;
    if (mine != kNoId && map.landmark(mine)) {
      corrected_by.erase(mine);
      map.merge_landmarks(mine, old_lm);
    } else {
      map.add_observation(old_lm, kf, static_cast<int>(i));
      map.update_landmark_appearance(old_lm);
    }
    ++fused;
  }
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
  if (config_.global_ba_iterations > 0) {
    BundleAdjustmentOptions o;
    o.iterations = config_.global_ba_iterations;
    report.ba = global_bundle_adjustment(map, camera_, o, stop);
  }
  if (!report.ba.ok)
    for (const auto& [id, lm] : map.landmarks()) map.update_landmark_appearance(id);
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
