// The incremental densifier: settling of keyframes, pair scheduling on TBB, per-pair results
// (see densifier.hpp for the policy; the fusion update is in densifier_fusion.cpp, the state both
// share in densifier_impl.hpp).
#include "core/dense/densifier.hpp"

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "core/base/log.hpp"
#include "core/dense/densifier_impl.hpp"
#include "core/dense/image_pyramid.hpp"

namespace qdslam {
namespace densify_internal {

// The camera of the images the densifier works on: the frames' own, or resized by
// DensifyConfig::image_scale.
PinholeCamera working_camera(const PinholeCamera& cam, double scale) {
  if (!(scale < 1.0)) return cam;
  return cam.resized(std::max(1, static_cast<int>(std::lround(cam.width() * scale))),
                     std::max(1, static_cast<int>(std::lround(cam.height() * scale))));
}

// What the densifier reads of a keyframe's frame, resized to w x h: grey and colour by area
// averaging, the valid mask so that a resized pixel is usable only when every pixel it covers
// was, the keypoints by cv::resize's pixel-centre convention.
FrameData resized_frame(const FrameData& f, int w, int h) {
  FrameData r;
  r.frame_index = f.frame_index;
  r.timestamp = f.timestamp;
  r.width = w;
  r.height = h;
  const double sx = static_cast<double>(w) / f.gray.cols, sy = static_cast<double>(h) / f.gray.rows;
  r.keypoints = f.keypoints;
  for (cv::KeyPoint& k : r.keypoints) {
    k.pt.x = static_cast<float>((k.pt.x + 0.5) * sx - 0.5);
    k.pt.y = static_cast<float>((k.pt.y + 0.5) * sy - 0.5);
    k.size = static_cast<float>(k.size * sx);
  }
  cv::resize(f.gray, r.gray, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  if (!f.color.empty()) cv::resize(f.color, r.color, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  if (!f.valid_mask.empty()) {
    cv::Mat m;
    cv::resize(f.valid_mask, m, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    r.valid_mask = m >= 255;
  }
  return r;
}

// A keyframe's frame on pyramid level `level` (image_pyramid.hpp), what fusion and the pairs' search
// read: grey and colour halved as cv::pyrDown does, the valid mask eroded by its kernel, keypoints
// at x / 2^level.
FrameData pyramid_frame(const FrameData& f, int level) {
  FrameData r;
  r.frame_index = f.frame_index;
  r.timestamp = f.timestamp;
  r.gray = pyramid_image(f.gray, level);
  r.color = pyramid_image(f.color, level);
  r.valid_mask = pyramid_mask(f.valid_mask, level);
  r.instrument_mask = f.instrument_mask;  // coarse: fusion brings it to its depth maps' size
  r.width = r.gray.cols;
  r.height = r.gray.rows;
  r.keypoints = f.keypoints;
  pyramid_keypoints(r.keypoints, level);
  return r;
}

}  // namespace densify_internal

void Densifier::Impl::background_loop() {
  std::unique_lock lock(mutex);
  for (;;) {
    wake.wait(lock, [this] { return background_work_locked(); });
    if (stop) return;
    ++busy;
    std::optional<PairKey> next;
    if (!pending.empty()) {
      next = pending.front();
      pending.pop_front();
      queued.erase(*next);
    } else if (!fusion_needed && !hook_waiting_locked()) {
      next = speculative_locked();  // only when the cloud is up to date (or another thread has the hook)
      if (next) ++stats.pairs_speculative;
    }
    if (next) {
      const PairKey k = *next;
      running.insert(k);
      ++in_pair;
      lock.unlock();
      // Isolated: while this thread waits inside the pair's own parallel loops it must not steal
      // a chunk of the other thread's post-processing (the hook) and hold its pair up with it.
      bool stored = false;
      const auto t0 = std::chrono::steady_clock::now();
      tbb::this_task_arena::isolate([&] { stored = process(k); });
      const double ms = ms_since(t0);
      lock.lock();
      stats.background_pair_ms += ms;
      --in_pair;
      running.erase(k);
      superseded.erase(k);
      if (stored) fusion_needed = true;
    }
    if (fusion_needed && !finished && hold == 0) {
      fusion_needed = false;
      const bool poses = pending.empty();  // read under the lock: finish() and add_snapshot() change it
      lock.unlock();
      const auto t0 = std::chrono::steady_clock::now();
      update_fusion(false, poses);
      const double ms = ms_since(t0);
      lock.lock();
      stats.background_fusion_ms += ms;
      hook_due = static_cast<bool>(hook);
    }
    if (hook_ready_locked() && hold == 0 && !finished && !stop) {
      hook_due = false;
      in_hook = true;
      // Started while pairs wait (its cloud too old): new pairs must not interrupt it, or a sweep
      // that outpaces the pairs would never see its cloud grow.
      hook_forced = !pending.empty();
      interrupt = false;  // set again by new pairs (unless forced), finish(), reset() or the destructor
      std::vector<KeyframeId> to_publish;
      for (KeyframeId id : in_cloud)
        if (!published.count(id)) to_publish.push_back(id);
      const UpdateHook h = hook;
      lock.unlock();
      const auto t0 = std::chrono::steady_clock::now();
      try {
        tbb::this_task_arena::isolate([&] { h(interrupt); });
      } catch (const std::exception& e) {
        log().error("densifier: the update hook failed: {}", e.what());
      }
      const double ms = ms_since(t0);
      lock.lock();
      stats.background_hook_ms += ms;
      ++stats.hook_runs;
      if (hook_forced) ++stats.hook_runs_forced;
      in_hook = false;
      hook_forced = false;
      last_hook_end = std::chrono::steady_clock::now();
      if (!interrupt) record_published_locked(to_publish);
    }
    --busy;
    idle.notify_all();
  }
}

PairRecordPtr Densifier::Impl::run_pair(const PairKey& k, const MapSnapshot& s, const Matcher& m) const {
  auto rec = std::make_shared<PairRecord>();
  const auto* a = s.keyframe(k.first);
  const auto* b = s.keyframe(k.second);
  if (!a || !b || !a->frame || !b->frame) {
    rec->reason = "keyframe " + std::to_string(!a || !a->frame ? k.first : k.second) + " is gone or has no frame";
    return rec;
  }
  rec->T_w_first = rec->T_w_first_matched = a->T_w_c;
  rec->T_w_second = rec->T_w_second_matched = b->T_w_c;
  MapSnapshot::KeyframeView first = *a, second = *b;
  first.frame = working_frame(a->frame);
  second.frame = working_frame(b->frame);
  PairInput in = keyframe_pair_input(s, first, second, pair_camera, pair_rays);
  in.level_rays_first = in.level_rays_second = rays;
  if (config.match_level > 0) {
    // The keyframes' level frames, made once for their fusion: the pair's search reads them too.
    const FrameDataPtr la = depth_frame(a->frame), lb = depth_frame(b->frame);
    in.level_gray_first = la->gray;
    in.level_valid_first = la->valid_mask;
    in.level_gray_second = lb->gray;
    in.level_valid_second = lb->valid_mask;
  }
  PairResult r = densify_pair(in, config, m);
  rec->samples = std::move(r.samples);
  rec->second_px = std::move(r.second_px);
  rec->median_depth = r.median_depth;
  rec->seeds = r.seeds;
  rec->propagated = r.propagated;
  rec->feature_ms = r.feature_ms;
  rec->propagation_ms = r.propagation_ms;
  rec->reason = r.reason.empty() ? std::string() : "pair " + std::to_string(k.first) + "-" + std::to_string(k.second) + ": " + r.reason;
  return rec;
}

PairRecordPtr Densifier::Impl::retriangulate(const PairRecord& old, const PairKey& k, const MapSnapshot& s) const {
  const auto t0 = std::chrono::steady_clock::now();
  auto rec = std::make_shared<PairRecord>(old);
  const auto* a = s.keyframe(k.first);
  const auto* b = s.keyframe(k.second);
  if (!a || !b) return rec;  // dropped by the caller: the pair is no longer in the graph
  rec->T_w_first = a->T_w_c;
  rec->T_w_second = b->T_w_c;
  retriangulate_samples(camera, rays, b->T_w_c.inverse() * a->T_w_c, old.median_depth, config, rec->samples,
                        rec->second_px);
  rec->feature_ms = 0.0;
  rec->propagation_ms = ms_since(t0);
  return rec;
}

bool Densifier::Impl::process(const PairKey& k) {
  MapSnapshotPtr snap;
  std::shared_ptr<const Matcher> m;
  PairRecordPtr old;
  std::uint64_t gen = 0, ticket = 0;
  {
    std::lock_guard lock(mutex);
    snap = latest;
    m = matcher;
    gen = generation;
    ticket = ++tickets;
    if (const auto d = done.find(k); d != done.end()) old = d->second;
  }
  if (!snap || !m) return false;
  // A done pair whose relative pose moved by less than the re-densification bounds keeps its
  // matches: they are triangulated again (a few ms instead of a pair's matching).
  const bool again = old && old->retriangulable() && update_needed(*old, *snap, k) != PairUpdate::kRedensify;
  auto rec = std::const_pointer_cast<PairRecord>(again ? retriangulate(*old, k, *snap) : run_pair(k, *snap, *m));
  rec->ticket = ticket;
  std::lock_guard lock(mutex);
  if (gen != generation || !latest || !in_graph_locked(k)) return false;  // culled, or left the graph meanwhile
  if (const auto d = done.find(k); d != done.end()) {
    if (d->second->ticket > ticket) return false;
    ++(again ? stats.pairs_retriangulated : stats.pairs_redone);
  }
  done[k] = rec;
  if (!again) {
    depth_only.erase(k.first);
  } else if (!dirty.count(k.first)) {
    depth_only.insert(k.first);
  }
  dirty.insert(k.first);
  if (again) {
    stats.retriangulation_ms += rec->propagation_ms;
  } else {
    stats.seeds += rec->seeds;
    stats.propagated += rec->propagated;
    stats.feature_ms += rec->feature_ms;
    stats.propagation_ms += rec->propagation_ms;
  }
  if (!rec->reason.empty()) stats.last_reason = rec->reason;
  return true;
}

void Densifier::Impl::switch_map_locked(std::uint64_t map_id) {
  if (latest && !done.empty()) {
    std::erase_if(shelf, [&](const ShelvedMap& m) { return m.map_id == latest->map_id; });
    shelf.push_back({latest->map_id, done, keyframes, in_cloud, published});
    if (shelf.size() > kShelvedMaps) shelf.pop_front();
  }
  forget_locked(true);
  const auto back = std::find_if(shelf.begin(), shelf.end(), [&](const ShelvedMap& m) { return m.map_id == map_id; });
  if (back == shelf.end()) return;
  done = std::move(back->done);
  keyframes = std::move(back->keyframes);
  in_cloud = std::move(back->in_cloud);
  published = std::move(back->published);
  shelf.erase(back);
  for (const auto& [k, r] : done) dirty.insert(k.first);
  fusion_needed = true;
  log().info("densifier: back in map {}: {} densified pairs kept", map_id, done.size());
}

void Densifier::Impl::carry_merges_locked(const MapSnapshot& s) {
  if (!s.merges || shelf.empty()) return;
  for (const MapMerge& merge : *s.merges) {
    const auto from =
        std::find_if(shelf.begin(), shelf.end(), [&](const ShelvedMap& m) { return m.map_id == merge.from_map; });
    if (from == shelf.end()) continue;
    std::map<KeyframeId, KeyframeId> to(merge.keyframes.begin(), merge.keyframes.end());
    const auto new_id = [&](KeyframeId id) {
      const auto it = to.find(id);
      return it != to.end() && s.keyframe(it->second) ? it->second : kNoId;
    };
    // Keyframe states under their new ids, settled where they were: the merge moved them by the
    // Sim3 (and its welding BA), which says nothing about whether local BA is done with them.
    for (const auto& [id, st] : from->keyframes) {
      const KeyframeId n = new_id(id);
      if (n == kNoId || keyframes.count(n)) continue;
      KeyframeState moved_state = st;
      moved_state.last_pose = s.keyframe(n)->T_w_c;
      moved_state.median_depth = st.median_depth * merge.scale;
      keyframes[n] = moved_state;
      if (from->in_cloud.count(id)) in_cloud.insert(n);
      if (from->published.count(id)) published.insert(n);
    }
    // A pair's samples are depths along the first keyframe's rays: the Sim3's scale is all that
    // changes them. Its poses only serve the relative-pose checks (update_needed), so scaling
    // their translations is enough: the welding BA's changes since then are then measured as
    // any other pose change (kept, triangulated again, or densified again).
    std::size_t carried = 0;
    for (const auto& [k, r] : from->done) {
      const PairKey n{new_id(k.first), new_id(k.second)};
      if (n.first == kNoId || n.second == kNoId || done.count(n) || queued.count(n) || running.count(n)) continue;
      auto rec = std::make_shared<PairRecord>(*r);
      for (DepthSample& d : rec->samples) {
        d.depth = static_cast<float>(d.depth * merge.scale);
        d.sigma = static_cast<float>(d.sigma * merge.scale);
      }
      rec->median_depth *= merge.scale;
      for (SE3d* T : {&rec->T_w_first, &rec->T_w_second, &rec->T_w_first_matched, &rec->T_w_second_matched})
        T->translation() *= merge.scale;
      done[n] = std::move(rec);
      dirty.insert(n.first);
      ++carried;
    }
    log().info("densifier: map {} merged into map {}: {} of its {} densified pairs carried over", merge.from_map,
               s.map_id, carried, from->done.size());
    shelf.erase(from);
    fusion_needed = true;
  }
}

Densifier::Densifier(const DensifyConfig& config, const PinholeCamera& camera, std::shared_ptr<const Matcher> matcher) {
  config.check();
  if (!matcher) throw InputError("Densifier: no matcher given");
  impl_ = std::make_unique<Impl>(config, camera, std::move(matcher));
  impl_->start_threads();
}

Densifier::~Densifier() { impl_->stop_threads(); }

void Densifier::add_snapshot(MapSnapshotPtr snapshot) {
  if (!snapshot || !impl_->config.enabled) return;
  // The graph and the median depths come from the snapshot alone: computed before locking.
  std::vector<GraphKeyframe> kfs;
  for (KeyframeId id : snapshot->keyframe_order)
    if (const auto* kf = snapshot->keyframe(id))
      kfs.push_back({id, kf->T_w_c, keyframe_median_depth(*snapshot, *kf).value_or(0.0)});
  NeighbourhoodGraph graph = build_neighbourhood_graph(kfs, impl_->config, impl_->camera);

  std::lock_guard lock(impl_->mutex);
  Impl& d = *impl_;
  if (d.latest && d.latest->map_id != snapshot->map_id) d.switch_map_locked(snapshot->map_id);
  d.latest = snapshot;
  d.keep_frames_of(*snapshot);
  d.carry_merges_locked(*snapshot);
  d.finished = false;
  std::map<KeyframeId, KeyframeState> next;
  for (const GraphKeyframe& k : kfs) {
    KeyframeState st;
    st.median_depth = k.median_depth;
    st.last_pose = k.T_w_c;
    const auto it = d.keyframes.find(k.id);
    if (it != d.keyframes.end()) {
      const double depth = k.median_depth > 0.0 ? k.median_depth : it->second.median_depth;
      st.stable = moved(it->second.last_pose, k.T_w_c, depth) ? 1 : std::min(it->second.stable + 1, 1 << 20);
      if (st.stable == 1) d.fusion_needed = true;
      if (st.stable > 1) st.last_pose = it->second.last_pose;  // compare against where it settled
      st.arrived = it->second.arrived;
    } else {
      st.stable = 1;
      st.arrived = std::chrono::steady_clock::now();
    }
    next[k.id] = st;
  }
  // A culled keyframe's own fusion goes too.
  for (const auto& [id, st] : d.keyframes)
    if (!next.count(id)) {
      d.dirty.insert(id);
      d.depth_only.erase(id);
    }
  d.keyframes = std::move(next);
  d.graph = std::move(graph);
  // A pair that is no longer an edge of the graph goes, whether a keyframe of it was culled or
  // the poses moved its baseline ratio out of [alpha_min, alpha_max] (or another partner ranks
  // better now); its reference keyframe is fused again without it, so the cloud is made of the
  // pairs a batch run over this snapshot would densify. Kept, such pairs made threaded SLAM runs'
  // incremental clouds worse than batch densification of the same map, with more points
  // (docs/dense.md, "Incremental and batch modes").
  for (auto it = d.done.begin(); it != d.done.end();) {
    if (!d.in_graph_locked(it->first)) {
      d.dirty.insert(it->first.first);
      d.depth_only.erase(it->first.first);
      ++d.stats.pairs_dropped;
      it = d.done.erase(it);
    } else {
      ++it;
    }
  }
  if (!d.dirty.empty()) d.fusion_needed = true;
  d.schedule_locked(false);
  if (!d.pending.empty() && !d.hook_forced)
    d.interrupt = true;  // pairs come before the hook (unless its cloud is too old)
  d.wake_locked();
}

PointCloud Densifier::cloud() const {
  std::lock_guard flock(impl_->fusion_mutex);
  if (!impl_->cache_valid) {
    impl_->cached = impl_->voxels ? impl_->voxels->cloud() : PointCloud{};
    impl_->cache_valid = true;
  }
  return impl_->cached;
}

PointCloud Densifier::finish() {
  Impl& d = *impl_;
  auto t0 = std::chrono::steady_clock::now();
  // The pending pairs first, then those a background thread is still on (redone here unless it
  // finishes them first: the background thread runs at a lower priority and would make us wait).
  std::vector<PairKey> todo, redo;
  {
    std::lock_guard lock(d.mutex);
    ++d.hold;
    d.interrupt = true;
    d.schedule_locked(true);
    todo.assign(d.pending.begin(), d.pending.end());
    redo.assign(d.running.begin(), d.running.end());
    for (const PairKey& k : todo) d.running.insert(k);
    d.pending.clear();
    d.queued.clear();
  }
  const std::size_t mine = todo.size();
  todo.insert(todo.end(), redo.begin(), redo.end());
  std::atomic<std::size_t> redone{0};
  tbb::parallel_for(
      std::size_t{0}, todo.size(),
      [&](std::size_t i) {
        if (i >= mine) {
          {
            std::lock_guard lock(d.mutex);
            if (!d.running.count(todo[i])) return;  // the background thread has finished it
          }
          ++redone;
        }
        d.process(todo[i]);
        if (i >= mine) {
          std::lock_guard lock(d.mutex);
          if (d.running.count(todo[i])) d.superseded.insert(todo[i]);
        }
      },
      tbb::simple_partitioner());
  {
    std::lock_guard lock(d.mutex);
    for (std::size_t i = 0; i < mine; ++i) d.running.erase(todo[i]);
  }
  const double pairs_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  {
    // A background thread may still be in a hook or a fusion update (not in a pair: those it is
    // still on were redone above and its late result is dropped by its older ticket).
    std::unique_lock lock(d.mutex);
    d.idle.wait(lock, [&] { return d.busy == d.in_pair; });
  }
  const double wait_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  const std::size_t fused = d.update_fusion(true);
  const double fusion_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  PointCloud c = cloud();
  const double cloud_ms = ms_since(t0);
  std::lock_guard lock(d.mutex);
  d.stats.finish_pairs = mine + redone.load();
  d.stats.finish_keyframes = fused;
  d.stats.finish_pairs_ms = pairs_ms;
  d.stats.finish_wait_ms = wait_ms;
  d.stats.finish_fusion_ms = fusion_ms;
  d.stats.finish_cloud_ms = cloud_ms;
  if (d.hook) {
    std::vector<KeyframeId> rest(d.in_cloud.begin(), d.in_cloud.end());
    d.record_published_locked(rest);
  }
  d.finished = true;  // nothing left for the background until the next snapshot
  d.fusion_needed = false;
  d.hook_due = false;
  d.release_locked();
  return c;
}

void Densifier::set_matcher(std::shared_ptr<const Matcher> m) {
  if (!m) throw InputError("Densifier::set_matcher: no matcher given");
  std::lock_guard lock(impl_->mutex);
  impl_->matcher = std::move(m);
}

void Densifier::reset() {
  {
    std::unique_lock lock(impl_->mutex);
    impl_->pending.clear();
    impl_->queued.clear();
    impl_->hold_and_wait(lock);
    impl_->forget_locked();
  }
  impl_->update_fusion();
  {
    std::lock_guard lock(impl_->mutex);
    impl_->hook_due = false;
    impl_->release_locked();
  }
  std::lock_guard flock(impl_->fusion_mutex);
  impl_->cached = {};
  impl_->cache_valid = true;
  impl_->points = 0;
}

DensifyStats Densifier::stats() const {
  std::lock_guard lock(impl_->mutex);
  DensifyStats s = impl_->stats;
  if (impl_->threads) s.background_cpu_ms = impl_->threads->cpu_ms();
  s.pairs_done = impl_->done.size();
  s.pairs_pending = impl_->pending.size() + impl_->running.size() - impl_->superseded.size();
  s.pairs_failed = 0;
  for (const auto& [k, r] : impl_->done)
    if (r->samples.empty()) ++s.pairs_failed;
  s.points = impl_->points;
  return s;
}

HeldOutReport Densifier::held_out_check(const PointCloud& cloud, double tolerance) const {
  Impl& d = *impl_;
  MapSnapshotPtr snapshot;
  {
    std::lock_guard lock(d.mutex);
    snapshot = d.latest;
  }
  std::vector<std::shared_ptr<const DepthMap>> depths;  // kept alive while the check runs
  std::vector<HeldOutView> views;
  HeldOutOptions options;
  options.tolerance = tolerance;
  {
    std::lock_guard flock(d.fusion_mutex);
    options.point_spacing = d.voxels ? d.voxels->voxel_size() : 0.0;
    for (const auto& [id, f] : d.fused) {
      if (!f.depth || !f.contributed) continue;
      HeldOutView v;
      v.id = id;
      v.depth = f.depth.get();
      v.camera = &d.camera;
      v.T_w_c = f.T_w_c;
      const MapSnapshot::KeyframeView* kf = snapshot ? snapshot->keyframe(id) : nullptr;
      if (kf && kf->frame)
        if (const FrameDataPtr w = d.depth_frame(kf->frame);
            w && w->valid_mask.cols == d.camera.width() && w->valid_mask.rows == d.camera.height())
          v.valid = w->valid_mask;
      depths.push_back(f.depth);
      views.push_back(v);
    }
  }
  return qdslam::held_out_check(cloud, views, options);
}

double Densifier::voxel_size() const {
  std::lock_guard flock(impl_->fusion_mutex);
  return impl_->voxels ? impl_->voxels->voxel_size() : 0.0;
}

void Densifier::set_update_hook(UpdateHook hook) {
  std::lock_guard lock(impl_->mutex);
  impl_->hook = std::move(hook);
}

std::size_t Densifier::graph_edges() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->graph.edges.size();
}

std::vector<std::string> Densifier::graph_rejections() const {
  std::lock_guard lock(impl_->mutex);
  std::vector<std::string> out;
  for (const auto& r : impl_->graph.rejected) out.push_back("keyframe " + std::to_string(r.keyframe) + ": " + r.reason);
  return out;
}

PointCloud densify_map_batch(const MapSnapshot& snapshot, const PinholeCamera& camera, const DensifyConfig& config,
                             const Matcher& matcher, DensifyStats* stats) {
  // Non-owning handles: the caller's objects outlive this call and the densifier inside it.
  Densifier d(config, camera, std::shared_ptr<const Matcher>(std::shared_ptr<const Matcher>(), &matcher));
  d.add_snapshot(MapSnapshotPtr(MapSnapshotPtr(), &snapshot));
  PointCloud c = d.finish();
  if (stats) *stats = d.stats();
  return c;
}

}  // namespace qdslam
