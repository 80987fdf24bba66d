// Map store operations (see map.hpp).
#include "core/map/map.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "core/base/error.hpp"

namespace qdslam {

Map::Map() {
  static std::atomic<std::uint64_t> next_id{1};
  id_ = next_id++;
}

KeyframeId Map::add_keyframe(FrameDataPtr frame, const SE3d& T_w_c) {
  const KeyframeId id = next_kf_;
  restore_keyframe(id, std::move(frame), T_w_c);
  return id;
}

Keyframe& Map::restore_keyframe(KeyframeId id, FrameDataPtr frame, const SE3d& T_w_c) {
  if (keyframes_.count(id)) throw InputError("map: keyframe id " + std::to_string(id) + " exists already");
  Keyframe kf;
  kf.id = id;
  kf.T_w_c = T_w_c;
  kf.landmarks.assign(frame ? frame->size() : 0, kNoId);
  kf.frame = std::move(frame);
  next_kf_ = std::max(next_kf_, id + 1);
  changed_keyframe(id);
  ++version_;
  return keyframes_.emplace(id, std::move(kf)).first->second;
}

LandmarkId Map::add_landmark(const Eigen::Vector3d& p_w, KeyframeId reference) {
  const LandmarkId id = next_lm_;
  Landmark& lm = restore_landmark(id, p_w);
  lm.reference = reference;
  lm.created_at_keyframe = keyframes_.size();
  return id;
}

Landmark& Map::restore_landmark(LandmarkId id, const Eigen::Vector3d& p_w) {
  if (landmarks_.count(id)) throw InputError("map: landmark id " + std::to_string(id) + " exists already");
  Landmark lm;
  lm.id = id;
  lm.p_w = p_w;
  next_lm_ = std::max(next_lm_, id + 1);
  changed_landmark(id);
  ++version_;
  return landmarks_.emplace(id, std::move(lm)).first->second;
}

void Map::add_observation(LandmarkId lm_id, KeyframeId kf_id, int kp) {
  Landmark* lm = find_landmark(lm_id);
  Keyframe* kf = find_keyframe(kf_id);
  if (!lm || !kf || kp < 0 || kp >= static_cast<int>(kf->landmarks.size())) return;
  changed_landmark(lm_id);
  changed_keyframe(kf_id);
  LandmarkId& slot = kf->landmarks[static_cast<size_t>(kp)];
  if (slot != kNoId && slot != lm_id) erase_observation(slot, kf_id);
  // A landmark is seen once per keyframe: an older link from another keypoint is dropped.
  if (auto it = lm->observations.find(kf_id); it != lm->observations.end() && it->second != kp) {
    kf->landmarks[static_cast<size_t>(it->second)] = kNoId;
  }
  lm->observations[kf_id] = kp;
  slot = lm_id;
  ++version_;
}

void Map::erase_observation(LandmarkId lm_id, KeyframeId kf_id) {
  Landmark* lm = find_landmark(lm_id);
  if (!lm) return;
  auto it = lm->observations.find(kf_id);
  if (it == lm->observations.end()) return;
  changed_landmark(lm_id);
  if (Keyframe* kf = find_keyframe(kf_id)) {
    auto& slot = kf->landmarks[static_cast<size_t>(it->second)];
    if (slot == lm_id) slot = kNoId;
    changed_keyframe(kf_id);
  }
  lm->observations.erase(it);
  if (lm->reference == kf_id && !lm->observations.empty()) lm->reference = lm->observations.begin()->first;
  ++version_;
}

void Map::erase_landmark(LandmarkId lm_id) {
  Landmark* lm = find_landmark(lm_id);
  if (!lm) return;
  for (const auto& [kf_id, kp] : lm->observations) {
    if (Keyframe* kf = find_keyframe(kf_id)) {
      auto& slot = kf->landmarks[static_cast<size_t>(kp)];
      if (slot == lm_id) slot = kNoId;
      changed_keyframe(kf_id);
    }
  }
  landmarks_.erase(lm_id);
  changed_landmark(lm_id);
  ++version_;
}

void Map::erase_keyframe(KeyframeId kf_id) {
  Keyframe* kf = find_keyframe(kf_id);
  if (!kf) return;
  const KeyframeId parent = kf->parent;
  std::vector<LandmarkId> seen;
  for (LandmarkId l : kf->landmarks)
    if (l != kNoId) seen.push_back(l);
  for (LandmarkId l : seen) erase_observation(l, kf_id);
  // Landmarks left with a single observation carry no triangulation: drop them.
  for (LandmarkId l : seen) {
    if (const Landmark* lm = find_landmark(l); lm && lm->observations.size() < 2) erase_landmark(l);
  }
  std::vector<KeyframeId> neighbours;
  if (auto it = covis_.find(kf_id); it != covis_.end()) {
    for (const auto& [other, w] : it->second) {
      covis_[other].erase(kf_id);
      neighbours.push_back(other);  // update_covisibility() below marks their views
    }
    covis_.erase(it);
  }
  keyframes_.erase(kf_id);
  changed_keyframe(kf_id);
  for (auto& [id, other] : keyframes_) {
    if (other.parent == kf_id) other.parent = parent;
  }
  for (KeyframeId n : neighbours) update_covisibility(n);
  ++version_;
}

void Map::merge_landmarks(LandmarkId from_id, LandmarkId into_id) {
  if (from_id == into_id) return;
  Landmark* from = find_landmark(from_id);
  Landmark* into = find_landmark(into_id);
  if (!from || !into) return;
  const auto obs = from->observations;
  into->visible += from->visible;
  into->found += from->found;
  erase_landmark(from_id);
  for (const auto& [kf_id, kp] : obs) {
    // Keep the existing observation when both were seen by the same keyframe.
    if (!find_landmark(into_id)->observations.count(kf_id)) add_observation(into_id, kf_id, kp);
  }
  update_landmark_appearance(into_id);
}

void Map::update_landmark_appearance(LandmarkId lm_id) {
  Landmark* lm = find_landmark(lm_id);
  if (!lm || lm->observations.empty()) return;
  changed_landmark(lm_id);
  std::vector<cv::Mat> descs;
  for (const auto& [kf_id, kp] : lm->observations) {
    const Keyframe* kf = find_keyframe(kf_id);
    if (kf && kf->frame) descs.push_back(kf->frame->descriptors.row(kp));
  }
  if (descs.empty()) return;
  // The most central descriptor: least median Hamming distance to the others.
  size_t best = 0;
  int best_median = std::numeric_limits<int>::max();
  std::vector<int> d(descs.size());
  for (size_t i = 0; i < descs.size(); ++i) {
    for (size_t j = 0; j < descs.size(); ++j) d[j] = orb_distance(descs[i].ptr<std::uint8_t>(), descs[j].ptr<std::uint8_t>());
    std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
    const int med = d[d.size() / 2];
    if (med < best_median) {
      best_median = med;
      best = i;
    }
  }
  lm->descriptor = descs[best].clone();  // a new buffer: snapshots may share the old one
  update_landmark_geometry(lm_id);
}

void Map::update_landmark_geometry(LandmarkId lm_id) {
  Landmark* lm = find_landmark(lm_id);
  if (!lm || lm->observations.empty()) return;
  changed_landmark(lm_id);
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  for (const auto& [kf_id, kp] : lm->observations) {
    const Keyframe* kf = find_keyframe(kf_id);
    if (kf && kf->frame) normal += (lm->p_w - kf->center()).normalized();
  }
  if (normal.norm() > 0) lm->normal = normal.normalized();

  const Keyframe* ref = find_keyframe(lm->reference);
  if (!ref) ref = find_keyframe(lm->observations.begin()->first);
  if (!ref || !ref->frame) return;
  const auto& fr = *ref->frame;
  const int kp = lm->observations.count(ref->id) ? lm->observations.at(ref->id) : -1;
  if (kp < 0) return;
  const int level = fr.keypoints[static_cast<size_t>(kp)].octave;
  const double dist = (lm->p_w - ref->center()).norm();
  lm->max_distance = dist * fr.relative_scale(level);
  lm->min_distance = lm->max_distance / fr.relative_scale(static_cast<int>(fr.level_scales.size()) - 1);
}

void Map::update_covisibility(KeyframeId kf_id) {
  Keyframe* kf = find_keyframe(kf_id);
  if (!kf) return;
  changed_keyframe(kf_id);
  std::unordered_map<KeyframeId, int> counts;
  for (LandmarkId l : kf->landmarks) {
    if (l == kNoId) continue;
    const Landmark* lm = find_landmark(l);
    if (!lm) continue;
    for (const auto& [other, kp] : lm->observations)
      if (other != kf_id) ++counts[other];
  }
  // Drop stale edges, then write the fresh weights on both sides.
  if (auto it = covis_.find(kf_id); it != covis_.end()) {
    for (const auto& [other, w] : it->second) {
      if (!counts.count(other)) {
        covis_[other].erase(kf_id);
        changed_covisibility(other, kf_id, 0);
      }
    }
  }
  for (const auto& [other, w] : counts) {
    int& back = covis_[other][kf_id];
    if (back != w) changed_covisibility(other, kf_id, w);
    back = w;
  }
  covis_[kf_id] = std::move(counts);
  if (kf->parent == kNoId || !find_keyframe(kf->parent)) {
    KeyframeId best = kNoId;
    int best_w = 0;
    for (const auto& [other, w] : covis_[kf_id]) {
      if (other < kf_id && (w > best_w || (w == best_w && other < best))) {
        best = other;
        best_w = w;
      }
    }
    kf->parent = best;
  }
  ++version_;
}

std::vector<KeyframeId> Map::covisible(KeyframeId kf, std::size_t n, int min_weight) const {
  std::vector<std::pair<int, KeyframeId>> v;
  if (auto it = covis_.find(kf); it != covis_.end()) {
    for (const auto& [other, w] : it->second)
      if (w >= min_weight && keyframes_.count(other)) v.push_back({w, other});
  }
  // Ties broken by id so that the order (and so the whole run) is deterministic.
  std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });
  if (n && v.size() > n) v.resize(n);
  std::vector<KeyframeId> out;
  out.reserve(v.size());
  for (const auto& [w, id] : v) out.push_back(id);
  return out;
}

int Map::covisibility_weight(KeyframeId a, KeyframeId b) const {
  auto it = covis_.find(a);
  if (it == covis_.end()) return 0;
  auto jt = it->second.find(b);
  return jt == it->second.end() ? 0 : jt->second;
}

Keyframe* Map::keyframe(KeyframeId id) {
  Keyframe* kf = find_keyframe(id);
  if (kf) changed_keyframe(id);
  return kf;
}
Keyframe* Map::find_keyframe(KeyframeId id) {
  auto it = keyframes_.find(id);
  return it == keyframes_.end() ? nullptr : &it->second;
}
const Keyframe* Map::keyframe(KeyframeId id) const {
  auto it = keyframes_.find(id);
  return it == keyframes_.end() ? nullptr : &it->second;
}
Landmark* Map::landmark(LandmarkId id) {
  Landmark* lm = find_landmark(id);
  if (lm) changed_landmark(id);
  return lm;
}
Landmark* Map::find_landmark(LandmarkId id) {
  auto it = landmarks_.find(id);
  return it == landmarks_.end() ? nullptr : &it->second;
}
const Landmark* Map::landmark(LandmarkId id) const {
  auto it = landmarks_.find(id);
  return it == landmarks_.end() ? nullptr : &it->second;
}

std::optional<double> Map::median_depth(KeyframeId kf_id) const {
  const Keyframe* kf = keyframe(kf_id);
  if (!kf) return std::nullopt;
  const SE3d T_c_w = kf->T_c_w();
  std::vector<double> z;
  for (LandmarkId l : kf->landmarks) {
    if (l == kNoId) continue;
    if (const Landmark* lm = landmark(l)) z.push_back((T_c_w * lm->p_w).z());
  }
  if (z.empty()) return std::nullopt;
  std::nth_element(z.begin(), z.begin() + static_cast<long>(z.size() / 2), z.end());
  return z[z.size() / 2];
}

std::optional<double> keyframe_median_depth(const MapSnapshot& snapshot, const MapSnapshot::KeyframeView& keyframe) {
  if (!keyframe.T_w_c.matrix().allFinite()) return std::nullopt;
  const SE3d T_c_w = keyframe.T_w_c.inverse();
  std::vector<double> z;
  z.reserve(keyframe.landmarks.size());
  for (LandmarkId id : keyframe.landmarks) {
    if (id == kNoId) continue;
    const auto* lm = snapshot.landmark(id);
    if (!lm) continue;
    const double d = (T_c_w * lm->p_w).z();
    if (d > 0.0 && std::isfinite(d)) z.push_back(d);
  }
  if (z.empty()) return std::nullopt;
  auto mid = z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2);
  std::nth_element(z.begin(), mid, z.end());
  return *mid;
}

void Map::changed_covisibility(KeyframeId other, KeyframeId kf, int weight) {
  if (changed_kf_.flag.size() > other && changed_kf_.flag[other]) return;
  // Not marked since the last snapshot, so its view's list is the strongest neighbours as they are
  // now (up to this change). The change matters if kf is on the list, or could now join it.
  const MapSnapshot::KeyframeView* v = keyframe_views_.get(other);
  if (!v) return changed_keyframe(other);
  const auto& list = v->covisible;
  const bool listed = std::any_of(list.begin(), list.end(), [kf](const auto& e) { return e.first == kf; });
  if (listed || (weight > 0 && (list.size() < MapSnapshot::KeyframeView::kViewCovisible || weight >= list.back().second)))
    changed_keyframe(other);
}

MapSnapshot::KeyframeView Map::keyframe_view(const Keyframe& kf) const {
  MapSnapshot::KeyframeView v;
  v.id = kf.id;
  v.T_w_c = kf.T_w_c;
  v.frame = kf.frame;
  v.landmarks = kf.landmarks;
  // The strongest neighbours: a partial sort of the weights (the same order as covisible()).
  auto it = covis_.find(kf.id);
  if (it != covis_.end()) {
    std::vector<std::pair<KeyframeId, int>> all;
    all.reserve(it->second.size());
    for (const auto& [other, w] : it->second)
      if (w > 0 && keyframes_.count(other)) all.push_back({other, w});
    auto stronger = [](const auto& a, const auto& b) { return a.second != b.second ? a.second > b.second : a.first < b.first; };
    const std::size_t n = std::min(all.size(), MapSnapshot::KeyframeView::kViewCovisible);
    std::partial_sort(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(n), all.end(), stronger);
    all.resize(n);
    v.covisible = std::move(all);
  }
  return v;
}

MapSnapshot::LandmarkView Map::landmark_view(const Landmark& lm) const {
  MapSnapshot::LandmarkView v{lm.id, lm.p_w, lm.descriptor, lm.normal, lm.min_distance,
                              lm.max_distance, static_cast<int>(lm.observations.size()), {}};
  v.observers.reserve(lm.observations.size());
  for (const auto& [kf, kp] : lm.observations) v.observers.push_back(kf);
  return v;
}

MapSnapshotPtr Map::snapshot() const {
  last_snapshot_changes_ = changed_kf_.ids.size() + changed_lm_.ids.size();
  for (KeyframeId id : changed_kf_.ids) {
    if (const Keyframe* kf = keyframe(id)) {
      keyframe_views_.insert_or_assign(id, keyframe_view(*kf));
    } else {
      keyframe_views_.erase(id);
    }
  }
  for (LandmarkId id : changed_lm_.ids) {
    if (const Landmark* lm = landmark(id)) {
      landmark_views_.insert_or_assign(id, landmark_view(*lm));
    } else {
      landmark_views_.erase(id);
    }
  }
  changed_kf_.reset();
  changed_lm_.reset();
  auto s = std::make_shared<MapSnapshot>();
  s->map_id = id_;
  s->version = version_;
  s->keyframes = keyframe_views_;  // shares every view (SharedTable)
  s->landmarks = landmark_views_;
  s->keyframe_order.reserve(keyframes_.size());
  for (const auto& [id, kf] : keyframes_) s->keyframe_order.push_back(id);
  s->merges = merges_;
  return s;
}

void Map::record_merge(MapMerge merge) {
  auto all = merges_ ? std::make_shared<std::vector<MapMerge>>(*merges_) : std::make_shared<std::vector<MapMerge>>();
  all->push_back(std::move(merge));
  merges_ = std::move(all);
  ++version_;
}

const std::vector<MapMerge>& Map::merges() const {
  static const std::vector<MapMerge> none;
  return merges_ ? *merges_ : none;
}

void Map::clear() {
  keyframes_.clear();
  landmarks_.clear();
  covis_.clear();
  keyframe_views_.clear();
  landmark_views_.clear();
  changed_kf_.reset();
  changed_lm_.reset();
  merges_.reset();
  ++version_;
}

}  // namespace qdslam
