// The incremental densifier: settling of keyframes, pair scheduling on TBB, per-pair results and
// the additive fusion (see densifier.hpp for the policy).
#include "core/dense/densifier.hpp"

#include <sys/resource.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "core/base/log.hpp"
#include "core/dense/fusion.hpp"
#include "core/dense/hole_fill.hpp"
#include "core/dense/neighbourhood_graph.hpp"

namespace qdslam {

namespace {

using PairKey = std::pair<KeyframeId, KeyframeId>;

struct PairRecord {
  std::vector<DepthSample> samples;
  SE3d T_w_first = SE3d::Identity(), T_w_second = SE3d::Identity();  // poses it was densified with
  std::size_t seeds = 0, propagated = 0;
  double feature_ms = 0, propagation_ms = 0;
  std::string reason;
  std::uint64_t ticket = 0;  // order in which its densification started (newer results win)
};
using PairRecordPtr = std::shared_ptr<const PairRecord>;

// The voxel grid is sized by the keyframes' median depth when the first points are fused; in an
// incremental run that is the depth of the first few keyframes. When the median over all
// keyframes has since moved by more than this fraction, the grid is rebuilt at the new size and
// every keyframe re-binned (the points per cell scale with the square of the size: without it the
// incremental cloud of a sweep that starts far away was 36 % sparser than the batch one).
constexpr double kVoxelRegridRelative = 0.1;

struct KeyframeState {
  SE3d last_pose = SE3d::Identity();
  int stable = 0;  // consecutive snapshots without a significant pose change
  double median_depth = 0.0;
};

struct FusedKeyframe {
  std::shared_ptr<const DepthMap> depth;  // from its pairs; null when it is no pair's reference
  SE3d T_w_c = SE3d::Identity();          // pose of the current contribution
  VoxelCloud::Contribution contribution;
  bool contributed = false;
  // Its consistent points (multi-view check): kept so that a pose change alone only re-bins them.
  std::shared_ptr<const std::vector<ConsistentPoint>> points;
};

double rotation_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / M_PI;
}

bool moved(const SE3d& a, const SE3d& b, double median_depth) {
  if (!a.matrix().allFinite() || !b.matrix().allFinite()) return true;
  return (a.translation() - b.translation()).norm() > kSettleMotion * median_depth ||
         rotation_deg(a.linear(), b.linear()) > kSettleAngleDeg;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// Lowers the calling thread's priority by `increment` nice levels. Linux applies setpriority with
// PRIO_PROCESS and a thread id to that thread alone. Raising a priority again needs privileges, so
// this is only ever done to threads the densifier owns. Failure is logged, not fatal.
void lower_thread_priority(int increment) {
  if (increment <= 0) return;
  const auto tid = static_cast<id_t>(gettid());
  errno = 0;
  const int now = getpriority(PRIO_PROCESS, tid);
  if (errno != 0 || setpriority(PRIO_PROCESS, tid, std::min(19, now + increment)) != 0)
    log().warn("densifier: cannot lower the background thread's priority (nice +{}): {}", increment,
               std::strerror(errno));
}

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
  r.normalized = f.normalized;
  r.level_scales = f.level_scales;
  cv::resize(f.gray, r.gray, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  if (!f.color.empty()) cv::resize(f.color, r.color, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  if (!f.valid_mask.empty()) {
    cv::Mat m;
    cv::resize(f.valid_mask, m, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    r.valid_mask = m >= 255;
  }
  return r;
}

}  // namespace

struct Densifier::Impl {
  Impl(const DensifyConfig& c, const PinholeCamera& cam, std::shared_ptr<const Matcher> m)
      : config(c), frame_camera(cam), camera(working_camera(cam, c.image_scale)),
        rays(std::make_shared<const RayTable>(camera)), matcher(std::move(m)) {}

  const DensifyConfig config;
  const PinholeCamera frame_camera;  // the frames' camera
  const PinholeCamera camera;        // the camera of the images densified (frame_camera resized by image_scale)
  const std::shared_ptr<const RayTable> rays;

  // Lock order: fusion_mutex before mutex.
  mutable std::mutex mutex;  // guards everything down to `stats`
  std::shared_ptr<const Matcher> matcher;
  MapSnapshotPtr latest;
  std::uint64_t generation = 0;  // bumped by reset / a new map: results of older work are dropped
  std::map<KeyframeId, KeyframeState> keyframes;
  NeighbourhoodGraph graph;
  std::map<PairKey, PairRecordPtr> done;
  std::deque<PairKey> pending;
  std::set<PairKey> queued, running;
  // Pairs a background thread is still on that finish() has densified itself: done, whatever the
  // background's late (older-ticket, dropped) result; not counted as pending.
  std::set<PairKey> superseded;
  std::set<KeyframeId> dirty;  // keyframes whose depth map must be rebuilt (their pairs changed)
  bool fusion_reset = false;
  bool fusion_needed = false;  // poses or keyframes changed: the background refreshes the cloud
  DensifyStats stats;
  std::uint64_t tickets = 0;
  // Background threads (densifier.hpp): they wait on `wake`; `busy` of them are working.
  std::condition_variable wake, idle;
  int busy = 0, in_pair = 0;  // working, and of those inside a pair's densification
  bool stop = false;          // destructor
  int hold = 0;               // finish() / reset() in progress: no new background work
  bool finished = false;      // after finish(), until the next snapshot: no background fusion or hook
  bool hook_due = false;      // the fused cloud changed since the hook last ran
  bool in_hook = false;       // a background thread runs the hook: the others do not wait on it
  UpdateHook hook;
  std::atomic<bool> interrupt{false};

  mutable std::mutex fusion_mutex;  // guards the fusion state below
  std::unique_ptr<VoxelCloud> voxels;
  double voxel_depth = 0.0;  // median keyframe depth the grid was sized with
  std::map<KeyframeId, FusedKeyframe> fused;
  std::set<KeyframeId> recheck;  // keyframes whose consistency / contribution must be redone
  std::set<KeyframeId> rebin;    // keyframes that only moved: their points are binned again
  mutable PointCloud cached;
  mutable bool cache_valid = false;
  std::atomic<std::size_t> points{0};

  std::unique_ptr<tbb::task_arena> arena;  // slots for the background threads only
  std::vector<std::thread> threads;

  // With image_scale < 1: each keyframe's frame resized once, for its pairs and its fusion alike,
  // keyed by the frame it was made from (kept alive with it); dropped with the keyframe.
  // Lock order: mutex before frames_mutex.
  mutable std::mutex frames_mutex;
  mutable std::map<const FrameData*, std::pair<FrameDataPtr, FrameDataPtr>> resized_frames;

  // The frame as the densifier works on it. A frame of another size than the camera's is passed
  // on as it is, for densify_pair to report.
  FrameDataPtr working_frame(const FrameDataPtr& f) const {
    if (!f || f->gray.empty() || (camera.width() == frame_camera.width() && camera.height() == frame_camera.height()) ||
        f->gray.cols != frame_camera.width() || f->gray.rows != frame_camera.height())
      return f;
    std::lock_guard lock(frames_mutex);
    auto it = resized_frames.find(f.get());
    if (it == resized_frames.end()) {
      auto r = std::make_shared<const FrameData>(resized_frame(*f, camera.width(), camera.height()));
      it = resized_frames.emplace(f.get(), std::make_pair(f, std::move(r))).first;
    }
    return it->second.second;
  }
  void keep_frames_of(const MapSnapshot& s) {
    std::set<const FrameData*> live;
    for (const auto& [id, kf] : s.keyframes) live.insert(kf.frame.get());
    std::lock_guard lock(frames_mutex);
    std::erase_if(resized_frames, [&](const auto& e) { return !live.count(e.first); });
  }

  void forget_locked() {
    ++generation;
    latest.reset();
    keyframes.clear();
    graph = {};
    done.clear();
    pending.clear();
    queued.clear();
    dirty.clear();
    fusion_reset = true;
    stats = {};
  }

  void queue_locked(const PairKey& k) {
    if (queued.count(k) || running.count(k)) return;
    queued.insert(k);
    pending.push_back(k);
  }

  bool needs_redensify(const PairRecord& r, const MapSnapshot& s, const PairKey& k) const {
    const auto* a = s.keyframe(k.first);
    const auto* b = s.keyframe(k.second);
    if (!a || !b) return false;
    const SE3d now = b->T_w_c.inverse() * a->T_w_c, then = r.T_w_second.inverse() * r.T_w_first;
    const double baseline = then.translation().norm();
    return (now.translation() - then.translation()).norm() > kRedensifyMotion * baseline ||
           rotation_deg(now.linear(), then.linear()) > kRedensifyAngleDeg;
  }

  // Queues the graph edges that are settled (or all of them) and not done or stale.
  void schedule_locked(bool all) {
    if (!latest) return;
    for (const GraphEdge& e : graph.edges) {
      const PairKey k{e.first, e.second};
      const auto a = keyframes.find(e.first), b = keyframes.find(e.second);
      if (a == keyframes.end() || b == keyframes.end()) continue;
      if (!all && (a->second.stable < kSettleSnapshots || b->second.stable < kSettleSnapshots)) continue;
      const auto d = done.find(k);
      if (d != done.end() && !needs_redensify(*d->second, *latest, k)) continue;
      queue_locked(k);
    }
  }

  void start_threads() {
    const int n = std::max(1, config.threads);
    // All slots reserved for these threads: TBB's own workers never join this arena.
    arena = std::make_unique<tbb::task_arena>(n, static_cast<unsigned>(n));
    for (int i = 0; i < n; ++i)
      threads.emplace_back([this] {
        lower_thread_priority(config.background_nice);
        arena->execute([this] { background_loop(); });
      });
  }

  void stop_threads() {
    {
      std::lock_guard lock(mutex);
      stop = true;
      interrupt = true;
      pending.clear();
      queued.clear();
    }
    wake.notify_all();
    for (std::thread& t : threads) t.join();
    threads.clear();
  }

  // A graph edge that is neither settled nor done with the current poses, whose keyframes have
  // both held still for kSpeculateSnapshots snapshots; the most stable first.
  std::optional<PairKey> speculative_locked() const {
    if (!config.speculative || !latest || finished) return std::nullopt;
    std::optional<PairKey> best;
    int best_stable = 0;
    for (const GraphEdge& e : graph.edges) {
      const PairKey k{e.first, e.second};
      if (queued.count(k) || running.count(k)) continue;
      const auto a = keyframes.find(e.first), b = keyframes.find(e.second);
      if (a == keyframes.end() || b == keyframes.end()) continue;
      const int st = std::min(a->second.stable, b->second.stable);
      if (st < kSpeculateSnapshots) continue;
      const auto d = done.find(k);
      if (d != done.end() && !needs_redensify(*d->second, *latest, k)) continue;
      if (!best || st > best_stable) {
        best = k;
        best_stable = st;
      }
    }
    return best;
  }

  bool background_work_locked() const {
    if (stop) return true;
    if (hold > 0) return false;
    if (!pending.empty()) return true;
    if (finished) return false;
    if (fusion_needed || hook_ready_locked()) return true;
    // A due hook goes before speculation (a thread may speculate once another runs the hook).
    return !hook_waiting_locked() && speculative_locked().has_value();
  }

  // The fused cloud changed since the hook last ran and no thread is running it.
  bool hook_waiting_locked() const { return hook_due && hook && !in_hook; }

  // The hook (background post-processing) starts only when no pair waits and none runs on another
  // thread: its cloud is superseded by the next pair anyway, and started beside a pair it took one
  // of the two cores for a whole update, so that in a real-time sweep the pairs fell behind
  // (docs/dense.md, "Incremental post-processing").
  bool hook_ready_locked() const { return hook_waiting_locked() && pending.empty() && in_pair == 0; }

  // One background thread: a pair, then the fusion update; the hook once nothing is waiting.
  void background_loop() {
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
        interrupt = false;  // set again by new pairs, finish(), reset() or the destructor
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
        in_hook = false;
      }
      --busy;
      idle.notify_all();
    }
  }

  void wake_locked() {
    if (background_work_locked()) wake.notify_all();
  }

  PairRecordPtr run_pair(const PairKey& k, const MapSnapshot& s, const Matcher& m) const {
    auto rec = std::make_shared<PairRecord>();
    const auto* a = s.keyframe(k.first);
    const auto* b = s.keyframe(k.second);
    if (!a || !b || !a->frame || !b->frame) {
      rec->reason = "keyframe " + std::to_string(!a || !a->frame ? k.first : k.second) + " is gone or has no frame";
      return rec;
    }
    rec->T_w_first = a->T_w_c;
    rec->T_w_second = b->T_w_c;
    MapSnapshot::KeyframeView first = *a, second = *b;
    first.frame = working_frame(a->frame);
    second.frame = working_frame(b->frame);
    const PairInput in = keyframe_pair_input(s, first, second, camera, rays);
    PairResult r = densify_pair(in, config, m);
    rec->samples = std::move(r.samples);
    rec->seeds = r.seeds;
    rec->propagated = r.propagated;
    rec->feature_ms = r.feature_ms;
    rec->propagation_ms = r.propagation_ms;
    rec->reason = r.reason.empty() ? std::string() : "pair " + std::to_string(k.first) + "-" + std::to_string(k.second) + ": " + r.reason;
    return rec;
  }

  // Runs one pair with the newest snapshot and matcher and stores the result, unless a result that
  // started later is stored already (finish() may redo a pair the background thread is still on).
  bool process(const PairKey& k) {
    MapSnapshotPtr snap;
    std::shared_ptr<const Matcher> m;
    std::uint64_t gen = 0, ticket = 0;
    {
      std::lock_guard lock(mutex);
      snap = latest;
      m = matcher;
      gen = generation;
      ticket = ++tickets;
    }
    if (!snap || !m) return false;
    auto rec = std::const_pointer_cast<PairRecord>(run_pair(k, *snap, *m));
    rec->ticket = ticket;
    std::lock_guard lock(mutex);
    if (gen != generation || !latest || !latest->keyframe(k.first) || !latest->keyframe(k.second)) return false;
    if (const auto d = done.find(k); d != done.end()) {
      if (d->second->ticket > ticket) return false;
      ++stats.pairs_redone;
    }
    done[k] = rec;
    dirty.insert(k.first);
    stats.seeds += rec->seeds;
    stats.propagated += rec->propagated;
    stats.feature_ms += rec->feature_ms;
    stats.propagation_ms += rec->propagation_ms;
    if (!rec->reason.empty()) stats.last_reason = rec->reason;
    return true;
  }

  // Brings the fusion up to date with the stored pair results and the current poses: new depth
  // maps for keyframes whose pairs changed, then the consistency check and voxel contribution of
  // every keyframe whose depth map, neighbours' depth maps or pose changed. A keyframe is only
  // checked once its neighbourhood's pairs are all done (or when `all`), so that in incremental
  // mode each keyframe is fused about once.
  // Returns the number of keyframes whose contribution was redone. `poses`: also follow keyframes
  // that only moved (the background defers that while pairs are waiting: in a SLAM run the local
  // BA window moves a dozen keyframes per snapshot, and re-binning them after every pair cost more
  // than the pairs). A keyframe that only moved is re-binned with its stored consistent points; its
  // neighbours' consistency checks are not redone for it (a move below the re-densification bounds
  // changes them by far less than their tolerance).
  std::size_t update_fusion(bool all = false, bool poses = true) {
    std::lock_guard flock(fusion_mutex);
    const auto t0 = std::chrono::steady_clock::now();
    bool regridded = false;  // the voxel grid was rebuilt: every stored keyframe is re-binned now
    struct DepthWork {
      KeyframeId id = kNoId;
      std::vector<PairRecordPtr> records;
    };
    std::vector<DepthWork> depth_work;
    std::map<KeyframeId, std::set<KeyframeId>> adjacent;
    std::set<KeyframeId> unfinished, gone;
    std::map<KeyframeId, std::pair<SE3d, FrameDataPtr>> views;
    {
      std::lock_guard lock(mutex);
      if (fusion_reset) {
        voxels.reset();
        fused.clear();
        recheck.clear();
        rebin.clear();
        cache_valid = false;
        fusion_reset = false;
      }
      if (!latest) return 0;
      std::vector<double> depths;
      for (const auto& [id, st] : keyframes)
        if (st.median_depth > 0.0) depths.push_back(st.median_depth);
      if (depths.empty() && !voxels) return 0;  // nothing can have been densified yet
      if (!depths.empty()) {
        std::nth_element(depths.begin(), depths.begin() + static_cast<std::ptrdiff_t>(depths.size() / 2), depths.end());
        const double median = depths[depths.size() / 2];
        if (!voxels || std::abs(median - voxel_depth) > kVoxelRegridRelative * voxel_depth) {
          if (voxels) {
            // Rebuilt: every contribution belongs to the old grid; binned again below.
            for (auto& [id, f] : fused) {
              if (!f.contributed) continue;
              f.contribution.clear();
              f.contributed = false;
              (f.points ? rebin : recheck).insert(id);
            }
            regridded = true;
          }
          voxels = std::make_unique<VoxelCloud>(config.voxel_footprints * median / camera.intrinsics().fx);
          voxel_depth = median;
        }
      }
      for (KeyframeId id : dirty) {
        DepthWork w;
        w.id = id;
        if (latest->keyframe(id))
          for (auto it = done.lower_bound({id, 0}); it != done.end() && it->first.first == id; ++it)
            if (latest->keyframe(it->first.second) && !it->second->samples.empty()) w.records.push_back(it->second);
        depth_work.push_back(std::move(w));
      }
      dirty.clear();
      for (const GraphEdge& e : graph.edges) {
        adjacent[e.first].insert(e.second);
        adjacent[e.second].insert(e.first);
        if (!done.count({e.first, e.second})) unfinished.insert(e.first);
      }
      for (const auto& [id, f] : fused) {
        const auto* kf = latest->keyframe(id);
        if (!kf) {
          gone.insert(id);
          continue;
        }
        const auto st = keyframes.find(id);
        if (poses && f.contributed && moved(f.T_w_c, kf->T_w_c, st == keyframes.end() ? 0.0 : st->second.median_depth))
          rebin.insert(id);
      }
      for (const auto& [id, kf] : latest->keyframes) views[id] = {kf.T_w_c, working_frame(kf.frame)};
    }
    // Two hops in the graph: the keyframes whose depth maps a keyframe is checked against.
    auto neighbourhood = [&](KeyframeId id) {
      std::set<KeyframeId> n;
      const auto a = adjacent.find(id);
      if (a == adjacent.end()) return n;
      for (KeyframeId j : a->second) {
        n.insert(j);
        if (const auto b = adjacent.find(j); b != adjacent.end()) n.insert(b->second.begin(), b->second.end());
      }
      n.erase(id);
      return n;
    };
    for (KeyframeId id : gone) {
      auto it = fused.find(id);
      if (it->second.contributed) voxels->remove(it->second.contribution);
      for (KeyframeId n : neighbourhood(id)) recheck.insert(n);
      fused.erase(it);
      recheck.erase(id);
      rebin.erase(id);
    }
    // New depth maps, in parallel (pure functions of the pair records).
    std::vector<std::shared_ptr<const DepthMap>> new_depths(depth_work.size());
    tbb::parallel_for(std::size_t{0}, depth_work.size(), [&](std::size_t i) {
      if (depth_work[i].records.empty()) return;
      std::vector<std::span<const DepthSample>> spans;
      for (const auto& r : depth_work[i].records) spans.emplace_back(r->samples);
      new_depths[i] = std::make_shared<const DepthMap>(fuse_reference_depths(spans, camera.width(), camera.height()));
    });
    for (std::size_t i = 0; i < depth_work.size(); ++i) {
      fused[depth_work[i].id].depth = new_depths[i];
      recheck.insert(depth_work[i].id);
      for (KeyframeId n : neighbourhood(depth_work[i].id)) recheck.insert(n);
    }
    // Keyframes to check now: their neighbourhood's pairs are all done (or everything is due).
    std::vector<KeyframeId> ready;
    for (auto it = recheck.begin(); it != recheck.end();) {
      const std::set<KeyframeId> nb = neighbourhood(*it);
      const bool now = all || (!unfinished.count(*it) && std::none_of(nb.begin(), nb.end(), [&](KeyframeId n) {
                                 return unfinished.count(n) > 0;
                               }));
      if (!views.count(*it)) {
        it = recheck.erase(it);
      } else if (now) {
        ready.push_back(*it);
        it = recheck.erase(it);
      } else {
        ++it;
      }
    }
    // Keyframes that only moved (and are not checked again anyway): binned again at their pose.
    const std::size_t full = ready.size();
    for (auto it = rebin.begin(); it != rebin.end();) {
      const auto fit = fused.find(*it);
      if (std::find(ready.begin(), ready.begin() + static_cast<std::ptrdiff_t>(full), *it) !=
              ready.begin() + static_cast<std::ptrdiff_t>(full) ||
          recheck.count(*it)) {
        it = rebin.erase(it);  // checked in full now, or later (at its pose then)
      } else if (!views.count(*it) || fit == fused.end() || !fit->second.points) {
        recheck.insert(*it);  // nothing stored to re-bin: a full check when its neighbourhood is ready
        it = rebin.erase(it);
      } else if (poses || regridded) {
        ready.push_back(*it);
        it = rebin.erase(it);
      } else {
        ++it;
      }
    }
    // Consistency and binning in parallel (reads the depth maps only), then the voxel updates.
    std::vector<VoxelCloud::Contribution> binned(ready.size());
    std::vector<std::shared_ptr<const std::vector<ConsistentPoint>>> checked(ready.size());
    // One byte per keyframe: the parallel bodies write neighbouring entries, which std::vector<bool>
    // packs into shared words (a data race ThreadSanitizer found).
    std::vector<char> has(ready.size(), 0);
    tbb::parallel_for(std::size_t{0}, ready.size(), [&](std::size_t i) {
      const KeyframeId id = ready[i];
      const auto fit = fused.find(id);
      if (fit == fused.end()) return;
      const FusedKeyframe& f = fit->second;
      const auto& [T_w_c, frame] = views.at(id);
      if (!f.depth || !T_w_c.matrix().allFinite()) return;
      if (i >= full) {
        checked[i] = f.points;
      } else {
        const DepthView ref{f.depth.get(), rays.get(), &camera, T_w_c};
        std::vector<DepthView> others;
        for (KeyframeId n : neighbourhood(id)) {
          const auto fn = fused.find(n);
          const auto vn = views.find(n);
          if (fn != fused.end() && fn->second.depth && vn != views.end() && vn->second.first.matrix().allFinite())
            others.push_back({fn->second.depth.get(), rays.get(), &camera, vn->second.first});
        }
        std::vector<ConsistentPoint> pts =
            consistent_points(ref, others, config.consistency_relative, config.consistency_min_agreeing);
        if (config.fill_holes) {
          const std::vector<ConsistentPoint> filled = fill_holes(pts, *rays, hole_fill_options(config));
          pts.insert(pts.end(), filled.begin(), filled.end());
        }
        checked[i] = std::make_shared<const std::vector<ConsistentPoint>>(std::move(pts));
      }
      KeyframeSurface surf;
      surf.points = *checked[i];
      surf.rays = rays.get();
      surf.T_w_c = T_w_c;
      if (frame && frame->color.size() == frame->gray.size()) surf.color = frame->color;
      if (frame) surf.gray = frame->gray;
      binned[i] = voxels->contribution(surf);
      has[i] = 1;
    });
    for (std::size_t i = 0; i < ready.size(); ++i) {
      const auto fit = fused.find(ready[i]);
      if (fit == fused.end()) continue;
      FusedKeyframe& f = fit->second;
      if (f.contributed) {
        voxels->remove(f.contribution);
        f.contribution.clear();
        f.contributed = false;
      }
      if (!has[i]) continue;
      voxels->add(binned[i]);
      f.contribution = std::move(binned[i]);
      f.points = std::move(checked[i]);
      f.contributed = true;
      f.T_w_c = views.at(ready[i]).first;
    }
    cache_valid = false;
    points = voxels->size();
    const double ms = ms_since(t0);
    std::lock_guard lock(mutex);
    stats.fusion_ms += ms;
    ++stats.fusion_updates;
    stats.fusion_keyframes += ready.size();
    return ready.size();
  }

  // Keeps the background threads from starting anything new and waits until none is working.
  void hold_and_wait(std::unique_lock<std::mutex>& lock) {
    ++hold;
    interrupt = true;
    idle.wait(lock, [this] { return busy == 0; });
  }
  void release_locked() {
    if (--hold == 0) interrupt = false;
    wake_locked();
  }
};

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
  if (d.latest && d.latest->map_id != snapshot->map_id) d.forget_locked();
  d.latest = snapshot;
  d.keep_frames_of(*snapshot);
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
    } else {
      st.stable = 1;
    }
    next[k.id] = st;
  }
  // Pairs with a culled keyframe go; their reference keyframe is fused again without them.
  for (auto it = d.done.begin(); it != d.done.end();) {
    if (!next.count(it->first.first) || !next.count(it->first.second)) {
      d.dirty.insert(it->first.first);
      it = d.done.erase(it);
    } else {
      ++it;
    }
  }
  for (const auto& [id, st] : d.keyframes)
    if (!next.count(id)) d.dirty.insert(id);
  d.keyframes = std::move(next);
  d.graph = std::move(graph);
  if (!d.dirty.empty()) d.fusion_needed = true;
  d.schedule_locked(false);
  if (!d.pending.empty()) d.interrupt = true;  // pairs come before the hook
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
  s.pairs_done = impl_->done.size();
  s.pairs_pending = impl_->pending.size() + impl_->running.size() - impl_->superseded.size();
  s.pairs_failed = 0;
  for (const auto& [k, r] : impl_->done)
    if (r->samples.empty()) ++s.pairs_failed;
  s.points = impl_->points;
  return s;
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
