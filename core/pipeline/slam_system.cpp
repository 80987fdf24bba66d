// SLAM stage wiring (see slam_system.hpp).
#include "core/pipeline/slam_system.hpp"

#include <chrono>

#include "core/base/log.hpp"

namespace qdslam {

SlamSystem::SlamSystem(const SystemConfig& config, const PinholeCamera& camera, RunMode mode)
    : config_(config),
      mode_(mode),
      tracker_(tracker_config(config), camera),
      mapper_(config.mapping, camera),
      mapping_({"local_mapping",
                LanePolicy::kBlocking,
                static_cast<std::size_t>(config.mapping.queue_capacity),
                mode,
                {1, config.mapping.thread_nice, false}},
               [this](MappingRequest& req) { run_mapping(req); }) {
  if (config_.loop.enabled || config_.loop.merge_maps) {
    if (config_.tracking.vocabulary.empty()) {
      log().warn(
          "loop closing and map merging are off: they recognise places with tracking.vocabulary, which is "
          "empty");
    } else {
      auto vocabulary = load_shared_vocabulary(resolve_vocabulary(config_.tracking.vocabulary, "tracking.vocabulary"));
      if (config_.loop.enabled) loop_ = std::make_unique<LoopCloser>(config_.loop, camera, vocabulary);
      if (config_.loop.merge_maps) merger_ = std::make_unique<MapMerger>(config_.loop, camera, vocabulary);
      // Sequential runs keep it on the mapping thread: their maps are reproducible.
      if (mode_ == RunMode::kThreaded && config_.loop.background_global_ba && config_.loop.global_ba_iterations > 0) {
        global_ba_ =
            std::make_unique<GlobalBaStage>(camera, config_.loop.global_ba_iterations, config_.loop.global_ba_nice);
        set_replay(false);
      }
    }
  }
}

SlamSystem::~SlamSystem() {
  // A loop's or a merge's global BA (seconds on a large map) ends after its current iteration,
  // and so does every bundle adjustment of the requests still waiting: a reset or a stop does not
  // wait for them.
  stopping_ = true;
  abort_ba_ = true;
  mapping_.stop();
  if (global_ba_) global_ba_->drop();
}

void SlamSystem::on_mapping_output(std::function<void(const MappingOutput&)> callback) {
  std::lock_guard lock(mutex_);
  callback_ = std::move(callback);
}

void SlamSystem::publish(const MapSnapshotPtr& s) {
  std::lock_guard lock(mutex_);
  latest_ = s;
}

std::vector<LoopReport> SlamSystem::loops() const {
  std::lock_guard lock(mutex_);
  return loops_;
}

std::vector<MergeReport> SlamSystem::merges() const {
  std::lock_guard lock(mutex_);
  return merges_;
}

std::size_t SlamSystem::loops_closed() const {
  std::lock_guard lock(mutex_);
  return loops_.size();
}

std::size_t SlamSystem::maps_merged() const {
  std::lock_guard lock(mutex_);
  return merges_.size();
}

std::size_t SlamSystem::maps_started() const {
  std::lock_guard lock(mutex_);
  return maps_started_;
}

std::size_t SlamSystem::atlas_maps() const {
  std::lock_guard lock(mutex_);
  return atlas_maps_;
}

std::shared_ptr<const Map> SlamSystem::final_map() const {
  std::shared_ptr<const Map> best = mapper_.shared_map();
  for (const auto& m : mapper_.atlas())
    if (!best || m->keyframe_count() > best->keyframe_count()) best = m;
  return best;
}

MapSnapshotPtr SlamSystem::final_snapshot() const {
  const auto best = final_map();
  if (!best) return nullptr;
  if (best == mapper_.shared_map()) return map();
  return best->snapshot();  // an atlas map: nothing mutates it, its snapshot is its last view
}

MapSnapshotPtr SlamSystem::map() const {
  std::lock_guard lock(mutex_);
  return latest_;
}

StageTimings SlamSystem::timings() const {
  std::lock_guard lock(mutex_);
  StageTimings t = timings_;
  if (mode_ == RunMode::kThreaded) {
    t.mapping_thread_cpu_ms = mapping_.cpu_ms();
  } else {
    for (std::size_t i = 0; i < t.mapping_cpu.size(); ++i) t.mapping_thread_cpu_ms += t.mapping_cpu[i].total_ms;
    for (double ms : t.loop_ms) t.mapping_thread_cpu_ms += ms;
  }
  return t;
}

void SlamSystem::load_map(std::shared_ptr<Map> map) {
  flush();
  auto snapshot = map->snapshot();
  mapper_.set_map(std::move(map));
  tracker_.reset("map loaded from file");
  tracker_.use_loaded_map(snapshot);
  publish(snapshot);
}

void SlamSystem::set_replay(bool replay) {
  replay_ = replay;
  const bool background = global_ba_ && !replay;
  if (loop_) loop_->set_defer_global_ba(background);
  if (merger_) merger_->set_defer_global_ba(background);
}

void SlamSystem::apply_global_ba() {
  Map* map = mapper_.mutable_map();
  if (!map) return;
  const std::optional<GlobalBaOutcome> r = global_ba_->apply_finished(*map);
  if (!r) return;
  log().info(
      "mapping: global BA (background, {:.0f} ms CPU) applied to map {}: {} keyframes corrected, {} followed, {} "
      "landmarks corrected, {} followed; reprojection RMS {:.2f} -> {:.2f} px",
      r->cpu_ms, r->map_id, r->keyframes_corrected, r->keyframes_followed, r->landmarks_corrected,
      r->landmarks_followed, r->report.initial_rms_px, r->report.final_rms_px);
}

void SlamSystem::run_mapping(MappingRequest& req) {
  const auto t0 = std::chrono::steady_clock::now();
  abort_ba_ = false;
  if (stopping_) abort_ba_ = true;  // after the store: a stop that raced it still wins
  if (global_ba_) {
    // A new map, a reset or a switch leaves the map the BA corrects: its result would not apply.
    if (!std::holds_alternative<KeyframeRequest>(req) && !std::holds_alternative<MaintenanceRequest>(req))
      global_ba_->drop();
    apply_global_ba();
  }
  auto* keyframe = std::get_if<KeyframeRequest>(&req);
  const bool is_keyframe = keyframe != nullptr;
  // Tracking deferred the densification's masks to the frames that become keyframes.
  double masks_ms = 0;
  if (keyframe) {
    const double c0 = thread_cpu_ms();
    keyframe->frame = tracker_.frame_builder().with_densification_masks(keyframe->frame);
    masks_ms = thread_cpu_ms() - c0;
  }
  MappingOutput out = mapper_.process(std::move(req), &abort_ba_);
  out.cpu.masks_ms = masks_ms;
  out.cpu.total_ms += masks_ms;
  LoopReport loop;
  if (loop_ && out.keyframe != kNoId) {
    if (Map* map = mapper_.mutable_map()) {
      loop_running_ = true;
      loop = loop_->process(*map, out.keyframe, &abort_ba_);
      loop_running_ = false;
      if (loop.searched && !loop.closed) log().debug("loop closing, keyframe {}: {}", loop.keyframe, loop.message);
      if (loop.closed) {
        if (loop.ba_deferred && global_ba_) global_ba_->start(*map);
        out.snapshot = map->snapshot();
        log().info("mapping: {} ({:.0f} ms detection, {:.0f} ms correction, {})", loop.message, loop.detect_ms,
                   loop.correct_ms,
                   loop.ba_deferred ? std::string("global BA in the background")
                                    : std::to_string(static_cast<int>(loop.ba_ms)) + " ms global BA");
      }
    }
  }
  MergeReport merge;
  if (merger_ && out.keyframe != kNoId && !loop.closed && !mapper_.atlas().empty()) {
    if (Map* map = mapper_.mutable_map()) {
      loop_running_ = true;
      merge = merger_->process(*map, out.keyframe, mapper_.atlas(), &abort_ba_);
      loop_running_ = false;
      if (merge.searched && !merge.merged) log().debug("map merging, keyframe {}: {}", merge.keyframe, merge.message);
      if (merge.merged) {
        mapper_.remove_from_atlas(merge.merged_map);
        if (merge.ba_deferred && global_ba_) global_ba_->start(*map);
        out.snapshot = map->snapshot();
        log().info("mapping: {} ({:.0f} ms detection, {:.0f} ms merging, {:.0f} ms BA{})", merge.message,
                   merge.detect_ms, merge.merge_ms, merge.ba_ms,
                   merge.ba_deferred ? ", the global BA in the background" : "");
      }
    }
  }
  const double ms = ms_since(t0);
  // A reset leaves no map: tracking then starts from nothing, so an empty snapshot is not published.
  if (out.snapshot) publish(out.snapshot);
  log().debug("mapping: {} ({:.1f} ms)", out.message, ms);
  std::function<void(const MappingOutput&)> cb;
  {
    std::lock_guard lock(mutex_);
    if (is_keyframe) {
      timings_.mapping_ms.push_back(ms);
      timings_.loop_ms.push_back(loop.detect_ms + loop.correct_ms + loop.ba_ms + merge.detect_ms + merge.merge_ms +
                                 merge.ba_ms);
      timings_.map_keyframes.push_back(out.snapshot ? out.snapshot->keyframes.size() : 0);
      timings_.map_landmarks.push_back(out.snapshot ? out.snapshot->landmarks.size() : 0);
      timings_.mapping_cpu.push_back(out.cpu);
      timings_.snapshot_changes.push_back(out.snapshot_changes);
    }
    if (loop.closed) loops_.push_back(loop);
    if (merge.merged) merges_.push_back(merge);
    maps_started_ = mapper_.maps_started();
    atlas_maps_ = mapper_.atlas().size();
    cb = callback_;
  }
  if (cb) cb(out);
}

TrackingOutput SlamSystem::track(const cv::Mat& image, std::size_t index, double timestamp, const cv::Mat& mask) {
  const auto t0 = std::chrono::steady_clock::now();
  const double cpu0 = thread_cpu_ms();
  const bool accepts = mode_ == RunMode::kSequential || !mapping_.full();
  TrackingOutput out = tracker_.process(image, index, timestamp, map(), accepts, mask);
  const double ms = ms_since(t0);
  const double cpu = thread_cpu_ms() - cpu0 + out.cpu.other_threads_ms;  // its parallel work included
  {
    std::lock_guard lock(mutex_);
    timings_.tracking_ms.push_back(ms);
    timings_.tracking_cpu_ms += cpu;
  }
  if (out.request) {
    if (std::holds_alternative<KeyframeRequest>(*out.request)) ++keyframes_requested_;
    // A backlog, or a keyframe arriving while a loop's global BA runs: let the BA finish early
    // (tracking would otherwise go on without new keyframes for the seconds a global BA takes).
    if (mode_ == RunMode::kThreaded && !replay_ && (mapping_.waiting() > 0 || loop_running_)) abort_ba_ = true;
    // Keyframe requests only come while the lane had room (a replay's lane is always empty here);
    // initial map / reset must never be lost. Sequential: mapped here, before the next frame.
    mapping_.post_urgent(std::move(*out.request));
    out.request.reset();
    // A replay has no camera that would drop frames meanwhile: the next frame waits until mapping
    // has processed this request, as in sequential mode, so tracking never runs ahead of the map it
    // is about to need, and a replay's trajectory is the sequential mode's (mapping, loop closing
    // and densification still run on their own threads).
    if (mode_ == RunMode::kThreaded && replay_) flush();
  }
  return out;
}

void SlamSystem::flush() {
  mapping_.flush();
  if (global_ba_ && global_ba_->pending()) {
    // Applied on the mapping thread, the map's owner, by a request of its own.
    global_ba_->wait();
    mapping_.post_urgent(MaintenanceRequest{});
    mapping_.flush();
  }
}

GlobalBaStats SlamSystem::global_ba_stats() const { return global_ba_ ? global_ba_->stats() : GlobalBaStats{}; }

}  // namespace qdslam
