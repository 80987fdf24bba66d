// Local mapping stage (see local_mapper.hpp).
#include "core/mapping/local_mapper.hpp"

#include <algorithm>
#include <set>
#include <utility>

#include "core/base/stage_clock.hpp"
#include "core/mapping/landmark_creation.hpp"

namespace qdslam {

LocalMapper::LocalMapper(const MappingConfig& config, const PinholeCamera& camera) : config_(config), camera_(camera) {
  validate_config(config_);
}

void LocalMapper::set_map(std::shared_ptr<Map> map) {
  map_ = std::move(map);
  recent_.clear();
  if (map_) ++maps_started_;
}

MappingOutput LocalMapper::process(MappingRequest request, const std::atomic<bool>* abort_ba) {
  const double t0 = thread_cpu_ms();
  MappingOutput out = process_request(std::move(request), abort_ba);
  out.cpu.total_ms = thread_cpu_ms() - t0;
  return out;
}

MappingOutput LocalMapper::process_request(MappingRequest request, const std::atomic<bool>* abort_ba) {
  MappingOutput out;
  if (auto* init = std::get_if<InitialMapRequest>(&request)) {
    retire_active();
    set_map(init->map);
    for (const auto& [id, lm] : map_->landmarks()) recent_.push_back(id);
    out.snapshot = map_->snapshot();
    out.message = "initial map: " + std::to_string(map_->keyframe_count()) + " keyframes, " +
                  std::to_string(map_->landmark_count()) + " landmarks";
    return out;
  }
  if (std::holds_alternative<MaintenanceRequest>(request)) {
    if (map_) out.snapshot = map_->snapshot();
    out.message = "maintenance";
    return out;
  }
  if (auto* reset = std::get_if<ResetRequest>(&request)) {
    map_.reset();
    recent_.clear();
    out.message = "map reset: " + reset->reason;
    return out;
  }
  if (auto* sw = std::get_if<SwitchMapRequest>(&request)) {
    if (map_ && map_->id() == sw->map_id) {
      out.snapshot = map_->snapshot();
      out.message = "map " + std::to_string(sw->map_id) + " is the active map already";
      return out;
    }
    const auto it = std::find_if(atlas_.begin(), atlas_.end(), [&](const auto& m) { return m->id() == sw->map_id; });
    if (it == atlas_.end()) {
      out.message = "map switch ignored: map " + std::to_string(sw->map_id) + " is not in the atlas";
      return out;
    }
    std::shared_ptr<Map> back = *it;
    atlas_.erase(it);
    retire_active();
    map_ = std::move(back);
    out.snapshot = map_->snapshot();
    out.message = "map " + std::to_string(sw->map_id) + " active again (" + std::to_string(map_->keyframe_count()) +
                  " keyframes)";
    return out;
  }
  auto& kreq = std::get<KeyframeRequest>(request);
  if (!map_) {
    out.message = "keyframe dropped: there is no map (tracking reset before it arrived)";
    return out;
  }
  if (kreq.map_id != map_->id()) {
    out.message = "keyframe dropped: it was tracked in map " + std::to_string(kreq.map_id) + ", the active map is " +
                  std::to_string(map_->id());
    return out;
  }
  return insert_keyframe(kreq, abort_ba);
}

void LocalMapper::retire_active() {
  if (map_ && map_->keyframe_count() > kYoungMapKeyframes && config_.atlas_maps > 0) {
    atlas_.push_back(map_);
    if (atlas_.size() > static_cast<std::size_t>(config_.atlas_maps)) atlas_.erase(atlas_.begin());
  }
  map_.reset();
  recent_.clear();
}

bool LocalMapper::remove_from_atlas(std::uint64_t map_id) {
  return std::erase_if(atlas_, [&](const auto& m) { return m->id() == map_id; }) > 0;
}

MappingOutput LocalMapper::insert_keyframe(KeyframeRequest& req, const std::atomic<bool>* abort_ba) {
  MappingOutput out;
  CpuLap lap;
  Map& map = *map_;
  for (const auto& [id, visible, found] : req.visibility) {
    if (Landmark* lm = map.landmark(id)) {
      lm->visible += visible;
      lm->found += found;
    }
  }
  const KeyframeId kf = map.add_keyframe(req.frame, req.T_w_c);
  out.keyframe = kf;
  for (size_t k = 0; k < req.landmarks.size(); ++k) {
    const LandmarkId l = req.landmarks[k];
    if (l == kNoId || !map.landmark(l)) continue;  // culled since tracking matched it
    map.add_observation(l, kf, static_cast<int>(k));
    map.update_landmark_appearance(l);
  }
  map.update_covisibility(kf);

  out.culled_landmarks = cull_recent_landmarks();
  lap(out.cpu.insert_ms);
  out.new_landmarks = triangulate_new_landmarks(kf);
  lap(out.cpu.triangulate_ms);
  out.fused = fuse_duplicates(kf);
  map.update_covisibility(kf);
  lap(out.cpu.fuse_ms);

  if (config_.ba_iterations > 0 && map.keyframe_count() > 2) {
    BundleAdjustmentOptions o;
    o.iterations = config_.ba_iterations;
    o.window_keyframes = config_.ba_window_keyframes;
    o.window_min_weight = config_.ba_window_min_weight;
    o.function_tolerance = config_.ba_function_tolerance;
    o.solver = config_.ba_solver == "ceres" ? BaSolver::kCeres : BaSolver::kSchur;
    out.ba = local_bundle_adjustment(map, kf, camera_, o, abort_ba);
  }
  lap(out.cpu.ba_ms);
  out.culled_keyframes = cull_redundant_keyframes(map, kf, config_);
  lap(out.cpu.cull_ms);
  out.snapshot = map.snapshot();
  out.snapshot_changes = map.last_snapshot_changes();
  lap(out.cpu.snapshot_ms);
  out.message = "keyframe " + std::to_string(kf) + ": +" + std::to_string(out.new_landmarks) + " landmarks, " +
                std::to_string(out.fused) + " fused, -" + std::to_string(out.culled_landmarks) + " culled, -" +
                std::to_string(out.culled_keyframes) + " keyframes";
  return out;
}

int LocalMapper::cull_recent_landmarks() {
  Map& map = *map_;
  const std::size_t now = map.keyframe_count();
  int culled = 0;
  std::vector<LandmarkId> still_recent;
  for (LandmarkId l : recent_) {
    const Landmark* lm = map.landmark(l);
    if (!lm) continue;
    const std::size_t age = now - std::min(now, lm->created_at_keyframe);
    if (lm->found_ratio() < config_.culling_min_found_ratio || (age >= 2 && lm->observations.size() <= 2)) {
      map.erase_landmark(l);
      ++culled;
    } else if (age < 3) {
      still_recent.push_back(l);
    }
  }
  recent_ = std::move(still_recent);
  return culled;
}

int LocalMapper::triangulate_new_landmarks(KeyframeId kf) {
  Map& map = *map_;
  const Keyframe* k = map.keyframe(kf);
  int created = 0;
  for (KeyframeId n : map.covisible(kf, static_cast<std::size_t>(config_.triangulation_neighbours))) {
    const Keyframe* nk = std::as_const(map).keyframe(n);
    const auto depth = map.median_depth(n);
    if (!nk || !depth || *depth <= 0) continue;
    if ((k->center() - nk->center()).norm() / *depth < config_.min_baseline_ratio) continue;
    const auto ids = triangulate_pair(map, kf, n, camera_, config_);
    recent_.insert(recent_.end(), ids.begin(), ids.end());
    created += static_cast<int>(ids.size());
    k = map.keyframe(kf);
  }
  return created;
}

int LocalMapper::fuse_duplicates(KeyframeId kf) {
  Map& map = *map_;
  std::vector<KeyframeId> targets = map.covisible(kf, static_cast<std::size_t>(config_.fusion_neighbours));
  std::set<KeyframeId> in(targets.begin(), targets.end());
  const size_t first = targets.size();
  for (size_t i = 0; i < first; ++i) {
    for (KeyframeId second : map.covisible(targets[i], 5)) {
      if (second != kf && in.insert(second).second) targets.push_back(second);
    }
  }
  auto landmarks_of = [&](KeyframeId id) {
    std::vector<LandmarkId> v;
    if (const Keyframe* k = std::as_const(map).keyframe(id))
      for (LandmarkId l : k->landmarks)
        if (l != kNoId) v.push_back(l);
    return v;
  };
  int fused = 0;
  const std::vector<LandmarkId> own = landmarks_of(kf);
  for (KeyframeId t : targets) fused += fuse_into_keyframe(map, t, own, camera_);
  std::vector<LandmarkId> theirs;
  std::set<LandmarkId> seen;
  for (KeyframeId t : targets)
    for (LandmarkId l : landmarks_of(t))
      if (seen.insert(l).second) theirs.push_back(l);
  fused += fuse_into_keyframe(map, kf, theirs, camera_);
  // Merges changed observation sets: refresh appearance and the graph around kf.
  for (LandmarkId l : landmarks_of(kf)) map.update_landmark_appearance(l);
  for (KeyframeId t : targets) map.update_covisibility(t);
  return fused;
}

}  // namespace qdslam
