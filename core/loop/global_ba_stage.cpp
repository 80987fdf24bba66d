// The background global bundle adjustment (see global_ba_stage.hpp).
#include "core/loop/global_ba_stage.hpp"

#include <unordered_set>
#include <utility>
#include <vector>

#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"

namespace qdslam {

GlobalBaStage::GlobalBaStage(const PinholeCamera& camera, int iterations, int nice)
    : camera_(camera),
      iterations_(iterations),
      stage_({"global_ba", LanePolicy::kLatestWins, 1, RunMode::kThreaded, StageThreadOptions{1, nice, false}},
             [this](Job& job) { run(job); }) {}

GlobalBaStage::~GlobalBaStage() {
  drop();
  stage_.cancel();
}

void GlobalBaStage::start(const Map& map) {
  Job job;
  job.map_id = map.id();
  job.copy = std::make_shared<Map>(map);
  job.poses_before = std::make_shared<std::unordered_map<KeyframeId, SE3d>>();
  job.points_before = std::make_shared<std::unordered_map<LandmarkId, Eigen::Vector3d>>();
  for (const auto& [id, kf] : map.keyframes()) job.poses_before->emplace(id, kf.T_w_c);
  for (const auto& [id, lm] : map.landmarks()) job.points_before->emplace(id, lm.p_w);
  job.stop = std::make_shared<std::atomic<bool>>(false);
  {
    std::lock_guard lock(mutex_);
    if (stop_) stop_->store(true);  // a running one: its result would be overtaken
    if (pending_) ++stats_.aborted;
    job.generation = ++generation_;
    stop_ = job.stop;
    finished_.reset();
    pending_ = true;
    ++stats_.started;
  }
  // Latest wins: a BA still waiting for the thread is replaced (it was aborted above).
  stage_.post(std::move(job));
}

void GlobalBaStage::drop() {
  std::lock_guard lock(mutex_);
  if (stop_) stop_->store(true);
  if (pending_) ++stats_.aborted;
  ++generation_;
  finished_.reset();
  pending_ = false;
}

bool GlobalBaStage::pending() const {
  std::lock_guard lock(mutex_);
  return pending_;
}

void GlobalBaStage::wait() { stage_.flush(); }

GlobalBaStats GlobalBaStage::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

void GlobalBaStage::run(Job& job) {
  if (job.stop->load()) return;  // aborted while it waited
  const double c0 = thread_cpu_ms();
  BundleAdjustmentOptions o;
  o.iterations = iterations_;
  o.remove_outliers = false;  // see the header: the copy's observations are the live map's
  const BundleAdjustmentReport report = global_bundle_adjustment(*job.copy, camera_, o, job.stop.get());
  const double ms = thread_cpu_ms() - c0;
  std::lock_guard lock(mutex_);
  stats_.cpu_ms += ms;
  if (job.stop->load() || job.generation != generation_) return;  // aborted meanwhile (counted there)
  if (!report.ok) {
    ++stats_.failed;
    pending_ = false;
    log().info("global BA (background) gave no result: {}", report.message);
    return;
  }
  finished_ = Finished{std::move(job), report, ms};
}

std::optional<GlobalBaOutcome> GlobalBaStage::apply_finished(Map& map) {
  std::optional<Finished> done;
  {
    std::lock_guard lock(mutex_);
    if (!finished_ || finished_->job.map_id != map.id()) return std::nullopt;
    done = std::move(finished_);
    finished_.reset();
    pending_ = false;
    ++stats_.applied;
  }
  const Job& job = done->job;
  GlobalBaOutcome out;
  out.map_id = map.id();
  out.report = done->report;
  out.cpu_ms = done->cpu_ms;
  const Map& reading = map;  // const reads mark nothing changed for the next snapshot
  // Each keyframe's correction: the BA's own, or its nearest optimised ancestor's.
  std::unordered_map<KeyframeId, SE3d> correction;
  for (const auto& [id, before] : *job.poses_before)
    if (const Keyframe* after = job.copy->keyframe(id); after && reading.keyframe(id))
      correction.emplace(id, after->T_w_c * before.inverse());
  auto correction_of = [&](KeyframeId id) -> const SE3d* {
    std::vector<KeyframeId> chain;
    std::unordered_set<KeyframeId> seen;
    const SE3d* found = nullptr;
    for (KeyframeId k = id; k != kNoId && seen.insert(k).second;) {
      if (auto it = correction.find(k); it != correction.end()) {
        found = &it->second;
        break;
      }
      chain.push_back(k);
      const Keyframe* kf = reading.keyframe(k);
      k = kf ? kf->parent : kNoId;
    }
    if (!found) return nullptr;
    const SE3d D = *found;
    for (KeyframeId k : chain) correction.emplace(k, D);  // memoised for its descendants
    return &correction.at(id);
  };
  std::vector<KeyframeId> ids;
  for (const auto& [id, kf] : reading.keyframes()) ids.push_back(id);
  for (KeyframeId id : ids) {
    const bool optimised = job.poses_before->count(id) > 0 && job.copy->keyframe(id) != nullptr;
    const SE3d* D = correction_of(id);
    if (!D) continue;
    Keyframe* kf = map.keyframe(id);
    kf->T_w_c = *D * kf->T_w_c;
    ++(optimised ? out.keyframes_corrected : out.keyframes_followed);
  }
  std::vector<LandmarkId> lms;
  for (const auto& [id, lm] : reading.landmarks()) lms.push_back(id);
  for (LandmarkId id : lms) {
    const Landmark* lm = reading.landmark(id);
    const auto before = job.points_before->find(id);
    const Landmark* after = job.copy->landmark(id);
    if (before != job.points_before->end() && after) {
      map.landmark(id)->p_w += after->p_w - before->second;
      ++out.landmarks_corrected;
    } else {
      KeyframeId r = reading.keyframe(lm->reference)
                         ? lm->reference
                         : (lm->observations.empty() ? kNoId : lm->observations.begin()->first);
      const auto c = r == kNoId ? correction.end() : correction.find(r);
      if (c == correction.end()) continue;
      Landmark* m = map.landmark(id);
      m->p_w = c->second * m->p_w;
      ++out.landmarks_followed;
    }
    map.update_landmark_geometry(id);
  }
  return out;
}

}  // namespace qdslam
