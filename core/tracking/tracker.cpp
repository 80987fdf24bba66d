// Tracking stage (see tracker.hpp): initialisation, motion-model and reference-keyframe tracking,
// local-map tracking, keyframe decision and relocalisation.
#include "core/tracking/tracker.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <opencv2/calib3d.hpp>
#include <set>
#include <unordered_set>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/mapping/bundle_adjustment.hpp"
#include "core/tracking/pose_optimizer.hpp"
#include "core/tracking/search.hpp"

namespace qdslam {

const char* to_string(TrackingState s) {
  switch (s) {
    case TrackingState::kNotInitialized: return "NOT_INITIALIZED";
    case TrackingState::kInitializing: return "INITIALIZING";
    case TrackingState::kOk: return "OK";
    case TrackingState::kLost: return "LOST";
    case TrackingState::kRelocalized: return "RELOCALIZED";
  }
  return "?";
}

namespace {

constexpr int kMinMotionMatches = 20;
constexpr std::size_t kYoungMapLostFrames = 5;
constexpr double kUrgentKeyframeRatio = 0.5;  // of the reference keyframe's tracked landmarks

std::size_t count_matches(const std::vector<LandmarkId>& m) {
  return static_cast<std::size_t>(std::count_if(m.begin(), m.end(), [](LandmarkId l) { return l != kNoId; }));
}

}  // namespace

Tracker::Tracker(const TrackerConfig& config, const PinholeCamera& camera)
    : cfg_(config.tracking), builder_(config.preprocess, config.features, camera, config.keep_images, true) {
  if (!cfg_.vocabulary.empty())
    vocabulary_ = load_shared_vocabulary(resolve_vocabulary(cfg_.vocabulary, "tracking.vocabulary"));
}

void Tracker::set_state(TrackingOutput& out, TrackingState s, const std::string& reason) {
  out.state_changed = out.state_changed || s != state_;
  state_ = s;
  out.state = s;
  out.reason = reason;
}

void Tracker::use_loaded_map(const MapSnapshotPtr& map) {
  map_ = map;
  // With no pose yet, the first frames relocalise against the loaded keyframes.
  state_ = TrackingState::kLost;
  lost_frames_ = 0;
}

void Tracker::reset(const std::string& reason) {
  log().info("tracking reset: {}", reason);
  state_ = TrackingState::kNotInitialized;
  map_.reset();
  previous_.reset();
  previous_retired_ = false;
  init_ref_.reset();
  last_.reset();
  velocity_.reset();
  visibility_.clear();
  tracked_peak_ = 0;
  lost_frames_ = 0;
  bow_.clear();
  pending_bow_.clear();
  places_.reset();
  indexed_.clear();
}

TrackingOutput Tracker::process(const cv::Mat& image, std::size_t frame_index, double timestamp,
                                const MapSnapshotPtr& latest, bool mapping_accepts, const cv::Mat& mask) {
  const double t0 = thread_cpu_ms();
  pose_cpu_ms_ = 0;
  helper_cpu_ms_ = 0;
  TrackingOutput out = process_frame(image, frame_index, timestamp, latest, mapping_accepts, mask);
  // This thread's CPU time and what its parallel loops ran on other threads: the pyramid's levels
  // and the projection searches.
  out.cpu.other_threads_ms = out.cpu.frame.orb.other_threads_ms + helper_cpu_ms_;
  out.cpu.total_ms = thread_cpu_ms() - t0 + out.cpu.other_threads_ms;
  out.cpu.pose_ms = pose_cpu_ms_;
  out.cpu.other_ms = std::max(0.0, out.cpu.total_ms - out.cpu.frame_ms - out.cpu.motion_ms - out.cpu.local_map_ms);
  return out;
}

TrackingOutput Tracker::process_frame(const cv::Mat& image, std::size_t frame_index, double timestamp,
                                      const MapSnapshotPtr& latest, bool mapping_accepts, const cv::Mat& mask) {
  TrackingOutput out;
  out.frame_index = frame_index;
  out.timestamp = timestamp;
  out.state = state_;
  if (!std::isfinite(timestamp) || (have_timestamp_ && timestamp <= last_timestamp_)) {
    out.skipped = true;
    out.reason = "frame " + std::to_string(frame_index) + " skipped: timestamp " + std::to_string(timestamp) +
                 " is not after the previous one (" + std::to_string(last_timestamp_) + ")";
    return out;
  }
  FrameDataPtr frame;
  CpuLap lap;
  try {
    frame = builder_.build(image, frame_index, timestamp, mask, &out.cpu.frame);
  } catch (const InputError& e) {
    out.skipped = true;
    out.reason = std::string("frame skipped: ") + e.what();
    return out;
  }
  lap(out.cpu.frame_ms);
  out.cpu.frame_ms += out.cpu.frame.orb.other_threads_ms;
  last_timestamp_ = timestamp;
  have_timestamp_ = true;
  out.features = static_cast<int>(frame->size());

  // Only newer copies of the map we track against: a snapshot of a map that was reset is stale.
  if (latest && map_ && latest->map_id == map_->map_id && latest->version > map_->version) {
    map_ = latest;
    reanchor_last_frame();
    adopt_pending_bow();
  }

  // A step's CPU: this thread's lap and what the step's searches ran on other threads since the last step.
  double helpers_counted = 0;
  auto step = [&](double& field) {
    lap(field);
    field += helper_cpu_ms_ - helpers_counted;
    helpers_counted = helper_cpu_ms_;
  };
  SE3d T_c_w = last_ ? last_->T_c_w : SE3d::Identity();
  std::vector<LandmarkId> matches(frame->size(), kNoId);
  KeyframeId reference = last_ ? last_->reference : kNoId;
  bool ok = false;
  std::string why;
  if (state_ == TrackingState::kNotInitialized || state_ == TrackingState::kInitializing) {
    const bool back = previous_ && return_to_previous(*frame, T_c_w, matches, reference, why);
    step(out.cpu.local_map_ms);
    if (!back) {
      try_initialize(frame, out);
      // The new map's InitialMapRequest sends the lost one to the atlas: going back to it from
      // now on takes a switch.
      if (map_ && previous_) previous_retired_ = true;
      out.map = map_;
      return out;
    }
    out.tracked = static_cast<int>(count_matches(matches));
    if (previous_retired_) out.request = SwitchMapRequest{map_->map_id};
    previous_retired_ = false;
    ok = true;
  } else if (state_ == TrackingState::kOk || state_ == TrackingState::kRelocalized) {
    ok = track_with_motion(*frame, T_c_w, matches);
    if (!ok) {
      T_c_w = last_->T_c_w;
      std::fill(matches.begin(), matches.end(), kNoId);
      ok = track_reference(*frame, T_c_w, matches);
    }
    step(out.cpu.motion_ms);
    if (ok) {
      out.tracked = track_local_map(*frame, T_c_w, matches, reference);
      ok = out.tracked >= cfg_.min_tracked;
    }
    step(out.cpu.local_map_ms);
    if (!ok) {
      why = "only " + std::to_string(out.tracked) + " landmarks tracked (< " + std::to_string(cfg_.min_tracked) + ")";
    }
  } else {  // LOST
    ok = relocalize(*frame, T_c_w, matches, reference, why);
    if (ok) out.tracked = static_cast<int>(count_matches(matches));
    step(out.cpu.local_map_ms);
  }

  if (!ok) {
    if (lost_frames_++ == 0) lost_since_ = timestamp;
    velocity_.reset();
    const bool young = map_ && map_->keyframes.size() <= kYoungMapKeyframes;
    if (young && lost_frames_ >= kYoungMapLostFrames) {
      const std::string reason = "lost with a young map (" + std::to_string(map_->keyframes.size()) +
                                 " keyframes): starting over; " + why;
      MapSnapshotPtr keep = std::move(previous_);  // the map lost before this young one stays in reach
      const bool retired = previous_retired_;
      reset(reason);
      previous_ = std::move(keep);
      previous_retired_ = retired;
      out.request = ResetRequest{reason};
      set_state(out, TrackingState::kNotInitialized, reason);
      out.state_changed = true;
      return out;
    }
    if (!young && map_ && cfg_.new_map_after_s >= 0 && timestamp - lost_since_ >= cfg_.new_map_after_s &&
        !cfg_.localization_only) {
      const std::string reason = "lost for " + std::to_string(timestamp - lost_since_) +
                                 " s: starting a new map (map " + std::to_string(map_->map_id) + " with " +
                                 std::to_string(map_->keyframes.size()) +
                                 " keyframes is kept and merged when recognised); " + why;
      MapSnapshotPtr lost = map_;
      auto bow = std::move(bow_);  // relocalisation in the lost map goes on with its keyframes' vectors
      reset(reason);
      previous_ = std::move(lost);
      previous_retired_ = false;  // local mapping keeps it active until a new map initialises
      bow_ = std::move(bow);
      set_state(out, TrackingState::kNotInitialized, reason);
      out.state_changed = true;
      return out;
    }
    set_state(out, TrackingState::kLost, why);
    return out;
  }

  // A new map that is no longer young: the lost one is reachable only by merging now.
  if (previous_ && map_ != previous_ && map_->keyframes.size() > kYoungMapKeyframes) previous_.reset();
  const TrackingState next = state_ == TrackingState::kLost ? TrackingState::kRelocalized : TrackingState::kOk;
  set_state(out, next, next == TrackingState::kRelocalized ? why : "tracking " + std::to_string(out.tracked) + " landmarks");
  lost_frames_ = 0;
  // After a relocalisation the last tracked frame is from before the loss: the motion since then
  // is no velocity. The next frame is predicted where this one is.
  if (next == TrackingState::kRelocalized) {
    velocity_ = SE3d::Identity();
  } else if (last_) {
    velocity_ = orthonormalized(T_c_w * last_->T_c_w.inverse());
  }
  out.T_w_c = T_c_w.inverse();

  out.tracked_points.reserve(static_cast<std::size_t>(out.tracked));
  for (size_t k = 0; k < matches.size(); ++k)
    if (matches[k] != kNoId) {
      ++visibility_[matches[k]].second;
      out.tracked_points.push_back(frame->keypoints[k].pt);
    }

  tracked_peak_ = std::max(tracked_peak_, out.tracked);
  // A frame that switched maps asks for no keyframe: the request slot carries the switch.
  const bool keyframe =
      !out.request && need_keyframe(out.tracked, reference, mapping_accepts, frame->frame_index, T_c_w);
  log().trace("frame {}: {} landmarks tracked, reference keyframe {}{}", frame->frame_index, out.tracked, reference,
              keyframe ? ", keyframe requested" : "");
  if (keyframe) {
    KeyframeRequest req;
    req.map_id = map_->map_id;
    req.frame = frame;
    req.T_w_c = T_c_w.inverse();
    req.landmarks = matches;
    for (const auto& [id, vf] : visibility_) req.visibility.emplace_back(id, vf.first, vf.second);
    std::sort(req.visibility.begin(), req.visibility.end());
    visibility_.clear();
    out.request = std::move(req);
    last_keyframe_frame_ = frame->frame_index;
    tracked_peak_ = 0;
    if (vocabulary_) pending_bow_[frame->frame_index] = {frame->timestamp, vocabulary_->transform(frame->descriptors)};
  }
  LastFrame lf;
  lf.frame = frame;
  lf.T_c_w = T_c_w;
  lf.matches = std::move(matches);
  lf.reference = reference;
  if (const auto* ref = map_->keyframe(reference)) {
    lf.T_c_ref = T_c_w * ref->T_w_c;
    out.reference = reference;
    out.T_c_ref = lf.T_c_ref;
  }
  last_ = std::move(lf);
  out.map = map_;
  return out;
}

void Tracker::reanchor_last_frame() {
  if (!last_ || !map_) return;
  if (const auto* ref = map_->keyframe(last_->reference))
    last_->T_c_w = orthonormalized(last_->T_c_ref * ref->T_w_c.inverse());
}

void Tracker::try_initialize(const FrameDataPtr& frame, TrackingOutput& out) {
  const auto min_features = static_cast<std::size_t>(cfg_.init_min_matches);
  if (!init_ref_ || init_ref_age_ >= static_cast<std::size_t>(cfg_.init_max_reference_age)) {
    if (frame->size() < min_features) {
      init_ref_.reset();
      set_state(out, TrackingState::kNotInitialized,
                "waiting for a textured frame (" + std::to_string(frame->size()) + " features < " +
                    std::to_string(min_features) + ")");
      return;
    }
    const bool replaced = static_cast<bool>(init_ref_);
    init_ref_ = frame;
    init_ref_age_ = 0;
    init_prev_matched_.clear();
    for (const auto& kp : frame->keypoints) init_prev_matched_.push_back(kp.pt);
    set_state(out, TrackingState::kInitializing,
              std::string(replaced ? "initialisation reference replaced (no success within " +
                                         std::to_string(cfg_.init_max_reference_age) + " frames); "
                                   : "") +
                  "reference frame " + std::to_string(frame->frame_index) + " with " + std::to_string(frame->size()) +
                  " features");
    return;
  }
  ++init_ref_age_;
  const FrameData& ref = *init_ref_;
  // Each reference keypoint searches around where it was last matched (the motion is smooth).
  std::vector<int> match_of_ref(ref.size(), -1);
  std::vector<int> best_for_cur(frame->size(), 256);
  std::vector<int> owner(frame->size(), -1);
  for (size_t i = 0; i < ref.size(); ++i) {
    if (!std::isfinite(ref.normalized[i].x())) continue;
    const auto near = frame->grid.query(init_prev_matched_[i], static_cast<float>(cfg_.init_search_radius_px));
    BestTwo b;
    for (int k : near) b.add(orb_distance(ref.descriptors, static_cast<int>(i), frame->descriptors, k), k);
    const int best = b.best, best_k = b.index;
    if (!b.found() || best > 50 || best > 0.9 * b.second) continue;
    if (best < best_for_cur[static_cast<size_t>(best_k)]) {
      if (owner[static_cast<size_t>(best_k)] >= 0) match_of_ref[static_cast<size_t>(owner[static_cast<size_t>(best_k)])] = -1;
      best_for_cur[static_cast<size_t>(best_k)] = best;
      owner[static_cast<size_t>(best_k)] = static_cast<int>(i);
      match_of_ref[i] = best_k;
    }
  }
  std::vector<FeatureMatch> fm;
  for (size_t i = 0; i < ref.size(); ++i)
    if (match_of_ref[i] >= 0) fm.push_back({static_cast<int>(i), match_of_ref[i], 0});
  filter_by_orientation(fm, ref.keypoints, frame->keypoints);

  std::vector<Eigen::Vector2d> xr, xc;
  std::vector<double> sigma;
  for (const auto& m : fm) {
    if (!std::isfinite(frame->normalized[static_cast<size_t>(m.train)].x())) continue;
    xr.push_back(ref.normalized[static_cast<size_t>(m.query)]);
    xc.push_back(frame->normalized[static_cast<size_t>(m.train)]);
    sigma.push_back(std::sqrt(frame->sigma2(static_cast<size_t>(m.train))));
    init_prev_matched_[static_cast<size_t>(m.query)] = frame->keypoints[static_cast<size_t>(m.train)].pt;
  }
  const auto& K = builder_.camera().intrinsics();
  const TwoViewResult r = initialize_two_view(xr, xc, sigma, K.fx, K.fy, cfg_);
  if (!r.ok) {
    set_state(out, TrackingState::kInitializing, "initialising: " + r.reason);
    return;
  }

  auto map = std::make_shared<Map>();
  // The map's first keyframes get their densification masks here (a keyframe request's on the
  // mapping thread, see frame_builder()).
  const KeyframeId k0 = map->add_keyframe(builder_.with_densification_masks(init_ref_), SE3d::Identity());
  const KeyframeId k1 = map->add_keyframe(builder_.with_densification_masks(frame), r.T_cur_ref.inverse());
  for (size_t j = 0, m = 0; j < fm.size(); ++j) {
    if (!std::isfinite(frame->normalized[static_cast<size_t>(fm[j].train)].x())) continue;
    const size_t idx = m++;
    if (!r.good[idx]) continue;
    const LandmarkId l = map->add_landmark(r.points_ref[idx], k0);
    map->add_observation(l, k0, fm[j].query);
    map->add_observation(l, k1, fm[j].train);
  }
  for (const auto& [id, lm] : map->landmarks()) map->update_landmark_appearance(id);
  map->update_covisibility(k0);
  map->update_covisibility(k1);
  BundleAdjustmentOptions ba;
  ba.iterations = 20;
  const auto report = global_bundle_adjustment(*map, builder_.camera(), ba);
  const auto median = map->median_depth(k0);
  if (!report.ok || !median || *median <= 0 || map->landmark_count() < static_cast<size_t>(cfg_.init_min_points)) {
    set_state(out, TrackingState::kInitializing,
              "initialising: the two-view map did not survive bundle adjustment (" +
                  std::to_string(map->landmark_count()) + " points; " + report.message + ")");
    return;
  }
  // Scale the map so the reference keyframe's median depth is 1: units are arbitrary in monocular SLAM.
  const double s = 1.0 / *median;
  for (const auto& [id, lm] : map->landmarks()) map->landmark(id)->p_w *= s;
  map->keyframe(k1)->T_w_c.translation() *= s;
  for (const auto& [id, lm] : map->landmarks()) map->update_landmark_appearance(id);

  map_ = map->snapshot();
  LastFrame lf;
  lf.frame = frame;
  lf.T_c_w = map->keyframe(k1)->T_c_w();
  lf.matches = map->keyframe(k1)->landmarks;
  lf.reference = k1;
  lf.T_c_ref = SE3d::Identity();
  last_ = std::move(lf);
  velocity_.reset();
  last_keyframe_frame_ = frame->frame_index;
  tracked_peak_ = 0;
  init_ref_.reset();
  out.tracked = static_cast<int>(map->landmark_count());
  out.T_w_c = map->keyframe(k1)->T_w_c;
  out.reference = k1;
  out.T_c_ref = SE3d::Identity();
  out.request = InitialMapRequest{map};
  set_state(out, TrackingState::kOk,
            r.reason + " (" + std::to_string(map->landmark_count()) + " after bundle adjustment; frames " +
                std::to_string(map->keyframe(k0)->frame->frame_index) + " and " + std::to_string(frame->frame_index) +
                ")");
}

int Tracker::optimize(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches) const {
  std::vector<PoseObservation> obs;
  std::vector<size_t> index;
  for (size_t k = 0; k < matches.size(); ++k) {
    if (matches[k] == kNoId) continue;
    const auto* lm = map_->landmark(matches[k]);
    if (!lm) {
      matches[k] = kNoId;
      continue;
    }
    obs.push_back({lm->p_w, f.normalized[k], f.level_scales[static_cast<size_t>(f.keypoints[k].octave)]});
    index.push_back(k);
  }
  const auto& K = builder_.camera().intrinsics();
  const double t0 = thread_cpu_ms();
  const PoseOptimizationResult r = optimize_pose(T_c_w, obs, K.fx, K.fy);
  pose_cpu_ms_ += thread_cpu_ms() - t0;
  if (!r.ok) return 0;
  T_c_w = r.T_c_w;
  for (size_t i = 0; i < index.size(); ++i)
    if (!r.inlier[i]) matches[index[i]] = kNoId;
  return r.inliers;
}

bool Tracker::track_with_motion(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches) {
  if (!velocity_ || !last_) return false;
  T_c_w = orthonormalized(*velocity_ * last_->T_c_w);
  std::vector<SearchCandidate> cands;
  const FrameData& lf = *last_->frame;
  for (size_t k = 0; k < last_->matches.size(); ++k) {
    if (last_->matches[k] == kNoId) continue;
    if (const auto* lm = map_->landmark(last_->matches[k])) cands.push_back({lm, lf.keypoints[k].octave});
  }
  ProjectionSearchOptions o;
  o.radius_px = cfg_.search_radius_px;
  o.view_checks = false;
  o.max_distance = 100;
  o.ratio = 0.9;
  // Frame-to-frame matches keep the rotation between the two images: a match whose keypoint angle
  // change disagrees with the dominant one is a wrong match that happens to lie near the prediction,
  // and such matches pull the pose towards the prediction (velocity errors would then feed back).
  std::unordered_map<LandmarkId, int> last_kp;
  for (size_t k = 0; k < last_->matches.size(); ++k)
    if (last_->matches[k] != kNoId) last_kp.emplace(last_->matches[k], static_cast<int>(k));
  auto search = [&] {
    search_by_projection(f, builder_.camera(), T_c_w, cands, o, matches, nullptr, &helper_cpu_ms_);
    std::vector<FeatureMatch> fm;
    for (size_t k = 0; k < matches.size(); ++k)
      if (matches[k] != kNoId) fm.push_back({last_kp.at(matches[k]), static_cast<int>(k), 0});
    filter_by_orientation(fm, lf.keypoints, f.keypoints);
    std::fill(matches.begin(), matches.end(), kNoId);
    for (const auto& m : fm) matches[static_cast<size_t>(m.train)] = last_->matches[static_cast<size_t>(m.query)];
    return static_cast<int>(fm.size());
  };
  int n = search();
  if (n < kMinMotionMatches) {
    std::fill(matches.begin(), matches.end(), kNoId);
    o.radius_px *= 2.0;
    n = search();
  }
  if (n < kMinMotionMatches) return false;
  return optimize(f, T_c_w, matches) >= 10;
}

bool Tracker::track_reference(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches) {
  if (!last_) return false;
  const auto* ref = map_->keyframe(last_->reference);
  if (!ref) return false;
  if (search_keyframe(f, *ref, *map_, 0.7, matches) < 15) return false;
  return optimize(f, T_c_w, matches) >= 10;
}

int Tracker::track_local_map(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches,
                             KeyframeId& reference) {
  // Local keyframes: those sharing the matched landmarks, then their best covisible neighbours.
  std::unordered_map<KeyframeId, int> votes;
  std::vector<LandmarkId> matched;
  for (LandmarkId l : matches) {
    if (l == kNoId) continue;
    const auto* lm = map_->landmark(l);
    if (!lm) continue;
    matched.push_back(l);
    for (KeyframeId k : lm->observers) ++votes[k];
  }
  if (votes.empty()) return 0;
  std::vector<std::pair<int, KeyframeId>> ranked;
  ranked.reserve(votes.size());
  for (const auto& [kid, c] : votes)
    if (map_->keyframe(kid)) ranked.push_back({c, kid});
  if (ranked.empty()) return 0;
  std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second > b.second;  // ties: the newer keyframe
  });
  reference = ranked.front().second;
  std::vector<KeyframeId> local;
  std::unordered_set<KeyframeId> in_local;
  for (const auto& [c, kid] : ranked) {
    if (static_cast<int>(local.size()) >= cfg_.local_keyframes) break;
    local.push_back(kid);
    in_local.insert(kid);
  }
  for (size_t i = 0; i < local.size() && static_cast<int>(local.size()) < 2 * cfg_.local_keyframes; ++i) {
    const auto* kv = map_->keyframe(local[i]);
    int added = 0;
    for (const auto& [nid, w] : kv->covisible) {
      if (added >= 3) break;
      if (map_->keyframe(nid) && in_local.insert(nid).second) {
        local.push_back(nid);
        ++added;
      }
    }
  }
  // Each landmark once: a stamp per landmark id (scratch kept across frames) instead of a set.
  ++stamp_;
  auto first_time = [this](LandmarkId l) {
    if (l >= stamps_.size()) stamps_.resize(std::max<std::size_t>(l + 1, stamps_.size() * 2), 0);
    if (stamps_[l] == stamp_) return false;
    stamps_[l] = stamp_;
    return true;
  };
  for (LandmarkId l : matched) first_time(l);
  std::vector<SearchCandidate> cands;
  for (KeyframeId kid : local) {
    for (LandmarkId l : map_->keyframe(kid)->landmarks) {
      if (l == kNoId || !first_time(l)) continue;
      if (const auto* lm = map_->landmark(l)) cands.push_back({lm, -1});
    }
  }
  ProjectionSearchOptions o;
  o.radius_px = cfg_.search_radius_px * (state_ == TrackingState::kRelocalized ? 1.5 : 0.5);
  o.max_distance = 80;
  o.ratio = 0.8;
  std::vector<char> in_image;
  search_by_projection(f, builder_.camera(), T_c_w, cands, o, matches, &in_image, &helper_cpu_ms_);
  // Visibility statistics for landmark culling in local mapping: the candidates in the image and
  // the landmarks matched before the search.
  for (std::size_t c = 0; c < cands.size(); ++c)
    if (in_image[c]) ++visibility_[cands[c].landmark->id].first;
  for (LandmarkId l : matched) ++visibility_[l].first;
  return optimize(f, T_c_w, matches);
}

bool Tracker::relocalize(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches, KeyframeId& reference,
                         std::string& why) {
  if (!map_ || map_->keyframes.empty()) {
    why = "no map to relocalise against";
    return false;
  }
  std::vector<std::pair<double, KeyframeId>> scored;
  if (vocabulary_) {
    adopt_pending_bow();
    std::erase_if(bow_, [&](const auto& e) { return !map_->keyframe(e.first); });  // culled keyframes
    // The inverted index scores only the keyframes that share a word with the frame.
    if (!places_ || places_map_ != map_->map_id) {
      places_ = std::make_unique<KeyframeDatabase>(vocabulary_->num_words());
      indexed_.clear();
      places_map_ = map_->map_id;
    }
    for (auto it = indexed_.begin(); it != indexed_.end();) {
      if (map_->keyframe(*it)) {
        ++it;
      } else {
        places_->erase(*it);
        it = indexed_.erase(it);
      }
    }
    for (const auto& [kid, kv] : map_->keyframes)
      if (indexed_.insert(kid).second) places_->add(kid, keyframe_bow(kv));
    const BowVector current = vocabulary_->transform(f.descriptors);
    for (const PlaceCandidate& c : places_->query(current, static_cast<std::size_t>(cfg_.reloc_candidates)))
      scored.push_back({c.score, c.id});
  } else {
    for (const auto& [kid, kv] : map_->keyframes)
      scored.push_back({thumbnail_similarity(f.thumbnail, kv.frame->thumbnail), kid});
  }
  std::sort(scored.begin(), scored.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });
  const auto& K = builder_.camera().intrinsics();
  int best_inliers = 0;
  for (int c = 0; c < std::min<int>(cfg_.reloc_candidates, static_cast<int>(scored.size())); ++c) {
    const auto& kv = *map_->keyframe(scored[static_cast<size_t>(c)].second);
    std::vector<LandmarkId> m(f.size(), kNoId);
    if (search_keyframe(f, kv, *map_, 0.75, m) < 15) continue;
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    std::vector<size_t> idx;
    for (size_t k = 0; k < m.size(); ++k) {
      if (m[k] == kNoId) continue;
      const auto* lm = map_->landmark(m[k]);
      obj.emplace_back(lm->p_w.x(), lm->p_w.y(), lm->p_w.z());
      img.emplace_back(f.normalized[k].x(), f.normalized[k].y());
      idx.push_back(k);
    }
    cv::Mat rvec, tvec;
    std::vector<int> inl;
    cv::setRNGSeed(static_cast<int>(cfg_.ransac_seed));
    const bool found = cv::solvePnPRansac(obj, img, cv::Mat::eye(3, 3, CV_64F), cv::noArray(), rvec, tvec, false, 300,
                                          static_cast<float>(2.5 / K.fx), 0.99, inl, cv::SOLVEPNP_EPNP);
    if (!found || static_cast<int>(inl.size()) < 10) continue;
    cv::Mat R;
    cv::Rodrigues(rvec, R);
    SE3d T = SE3d::Identity();
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) T.linear()(i, j) = R.at<double>(i, j);
      T.translation()(i) = tvec.at<double>(i);
    }
    if (optimize(f, T, m) < 10) continue;
    KeyframeId ref = kv.id;
    const int inliers = track_local_map(f, T, m, ref);
    if (inliers > best_inliers) best_inliers = inliers;
    if (inliers >= cfg_.reloc_min_inliers) {
      T_c_w = T;
      matches = std::move(m);
      reference = ref;
      why = "relocalised against keyframe " + std::to_string(kv.id) + " with " + std::to_string(inliers) + " inliers";
      return true;
    }
  }
  why = "relocalisation failed (best " + std::to_string(best_inliers) + " inliers of " +
        std::to_string(cfg_.reloc_min_inliers) + " needed)";
  return false;
}

bool Tracker::return_to_previous(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches,
                                 KeyframeId& reference, std::string& why) {
  map_ = previous_;
  const TrackingState was = state_;
  state_ = TrackingState::kLost;  // relocalisation's search radius
  if (relocalize(f, T_c_w, matches, reference, why)) {
    why = "back in map " + std::to_string(map_->map_id) + ": " + why;
    init_ref_.reset();
    previous_.reset();
    return true;  // state_ stays LOST: the frame becomes RELOCALIZED
  }
  state_ = was;
  map_.reset();
  return false;
}

void Tracker::adopt_pending_bow() {
  if (!vocabulary_ || !map_) return;
  if (bow_map_ != map_->map_id) {
    bow_.clear();
    bow_map_ = map_->map_id;
  }
  if (pending_bow_.empty() || map_->keyframe_order.empty()) return;
  // Newest keyframes first: the pending frames are the latest keyframe requests.
  for (auto it = map_->keyframe_order.rbegin(); it != map_->keyframe_order.rend() && !pending_bow_.empty(); ++it) {
    const auto* kv = map_->keyframe(*it);
    if (!kv || bow_.count(kv->id)) continue;
    const auto p = pending_bow_.find(kv->frame->frame_index);
    if (p == pending_bow_.end() || p->second.timestamp != kv->frame->timestamp) continue;
    bow_.emplace(kv->id, std::move(p->second.bow));
    pending_bow_.erase(p);
  }
  // Requests older than the newest keyframe that found no keyframe were not inserted.
  const auto* newest = map_->keyframe(map_->keyframe_order.back());
  std::erase_if(pending_bow_, [&](const auto& e) { return newest && e.first < newest->frame->frame_index; });
}

const BowVector& Tracker::keyframe_bow(const MapSnapshot::KeyframeView& kf) {
  if (auto it = bow_.find(kf.id); it != bow_.end()) return it->second;
  // Not requested by this tracker (the initial map's two, a loaded map's): computed once now.
  return bow_.emplace(kf.id, vocabulary_->transform(kf.frame->descriptors)).first->second;
}

bool Tracker::need_keyframe(int tracked, KeyframeId reference, bool mapping_accepts, std::size_t frame_index,
                            const SE3d& T_c_w) const {
  if (!mapping_accepts || !map_ || cfg_.localization_only) return false;
  const auto* ref = map_->keyframe(reference);
  if (!ref) return false;
  const std::size_t since = frame_index >= last_keyframe_frame_ ? frame_index - last_keyframe_frame_ : 0;
  const int min_obs = map_->keyframes.size() <= 2 ? 2 : 3;
  int ref_tracked = 0;
  for (LandmarkId l : ref->landmarks) {
    if (l == kNoId) continue;
    if (const auto* lm = map_->landmark(l); lm && lm->observations >= min_obs) ++ref_tracked;
  }
  // Keyframes by need. A frame tracking few landmarks (real low-texture video: 80-250) asks early,
  // on the reference keyframe's ratio and the baseline. One tracking plenty asks only once it
  // lost keyframe_lost_ratio of the most a frame tracked since the last request (the view moved
  // on) or keyframe_max_gap passed: there the ratio rule fires two frames after every keyframe
  // (a frame re-finds ~80 % of its reference's landmarks even without motion), and the keyframes
  // it made were culled as redundant or took CPU from densification.
  const bool comfortable = cfg_.keyframe_comfort_tracked > 0 && tracked >= cfg_.keyframe_comfort_tracked;
  const bool weak = comfortable ? tracked < cfg_.keyframe_lost_ratio * tracked_peak_
                                : tracked < cfg_.keyframe_tracked_ratio * ref_tracked;
  const double baseline_ratio = comfortable ? 0.0 : cfg_.keyframe_max_baseline_ratio;
  // The minimum gap throttles keyframes while tracking is comfortable; a frame that already lost
  // half of the reference's landmarks (fast motion: KITTI, the sparse sinus frames) does not wait.
  const bool urgent = tracked < kUrgentKeyframeRatio * ref_tracked;
  if (since < static_cast<std::size_t>(cfg_.keyframe_min_gap) && !urgent) return false;
  bool overdue = since >= static_cast<std::size_t>(cfg_.keyframe_max_gap);
  if (!overdue && baseline_ratio > 0) {
    if (const auto depth = keyframe_median_depth(*map_, *ref)) {
      const double baseline = (T_c_w.inverse().translation() - ref->T_w_c.translation()).norm();
      overdue = baseline > baseline_ratio * *depth;
    }
  }
  return tracked > cfg_.keyframe_min_tracked && (weak || overdue);
}

}  // namespace qdslam
