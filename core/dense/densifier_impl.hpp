// Internal to the densifier (densifier.cpp, densifier_fusion.cpp): its state and the types it
// keeps per pair and per keyframe. Not part of the public API (densifier.hpp).
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/base/stage_clock.hpp"
#include "core/base/stage_threads.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/fusion.hpp"
#include "core/dense/neighbourhood_graph.hpp"

namespace qdslam {
namespace densify_internal {

using PairKey = std::pair<KeyframeId, KeyframeId>;

struct PairRecord {
  std::vector<DepthSample> samples;
  std::vector<Eigen::Vector2f> second_px;  // the samples' matches in the second image (same order)
  double median_depth = 0.0;               // of the depth range the matches were searched in
  SE3d T_w_first = SE3d::Identity(), T_w_second = SE3d::Identity();  // poses the samples were triangulated with
  SE3d T_w_first_matched = SE3d::Identity(), T_w_second_matched = SE3d::Identity();  // and matched with
  // Its matches can be triangulated again (it has samples, each with its second-image position).
  bool retriangulable() const { return !samples.empty() && second_px.size() == samples.size(); }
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
// incremental cloud of a sweep that starts far away would be much sparser than the batch one).
constexpr double kVoxelRegridRelative = 0.1;

// Maps whose pair results the densifier keeps after the active map replaced them: the atlas's
// default size (mapping.atlas_maps). A map the atlas dropped leaves the shelf as newer maps come.
constexpr std::size_t kShelvedMaps = 8;

struct KeyframeState {
  SE3d last_pose = SE3d::Identity();
  int stable = 0;  // consecutive snapshots without a significant pose change
  double median_depth = 0.0;
  std::chrono::steady_clock::time_point arrived{};  // first snapshot that held it
};

struct FusedKeyframe {
  std::shared_ptr<const DepthMap> depth;  // from its pairs; null when it is no pair's reference
  SE3d T_w_c = SE3d::Identity();          // pose of the current contribution
  VoxelCloud::Contribution contribution;
  bool contributed = false;
  // Its consistent points (multi-view check): kept so that a pose change alone only re-bins them.
  std::shared_ptr<const std::vector<ConsistentPoint>> points;
  // The keyframes whose depth maps that check used (sorted): when the graph no longer gives the
  // same ones (a culled neighbour, an edge gone), the check is redone.
  std::vector<KeyframeId> checked_with;
  // The noise scale that check measured (fusion.hpp): how far the depths disagree with their
  // neighbours' in predicted sigmas; 1 = as predicted, or not measured.
  double noise_scale = 1.0;
};

inline double rotation_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / M_PI;
}

inline bool moved(const SE3d& a, const SE3d& b, double median_depth) {
  if (!a.matrix().allFinite() || !b.matrix().allFinite()) return true;
  return (a.translation() - b.translation()).norm() > kSettleMotion * median_depth ||
         rotation_deg(a.linear(), b.linear()) > kSettleAngleDeg;
}

// Defined in densifier.cpp.
PinholeCamera working_camera(const PinholeCamera& cam, double scale);
FrameData resized_frame(const FrameData& f, int w, int h);
FrameData pyramid_frame(const FrameData& f, int level);

}  // namespace densify_internal

using namespace densify_internal;  // NOLINT: Impl below and its two source files use these throughout

// Large class: the incremental densifier's state behind one mutex — the settled-pair schedule,
// the per-pair results, the background threads' bookkeeping — and the fusion state they update.
// Its invariants span all of it (a pair is in at most one of queued / running / done; results of
// an older generation are dropped; fusion_mutex is taken before mutex), so it stays one struct;
// its code is split by concern: scheduling and pairs in densifier.cpp, fusion in densifier_fusion.cpp.
struct Densifier::Impl {
  Impl(const DensifyConfig& c, const PinholeCamera& cam, std::shared_ptr<const Matcher> m)
      : config(with_level(c, working_camera(cam, c.image_scale).width())),
        frame_camera(cam),
        pair_camera(working_camera(cam, c.image_scale)),
        camera(pair_camera.pyramid_level(config.match_level)),
        rays(std::make_shared<const RayTable>(camera)),
        pair_rays(config.match_level > 0 ? std::make_shared<const RayTable>(pair_camera) : rays),
        matcher(std::move(m)) {}

  // The config with match_level resolved for the pairs' image width (never kAutoMatchLevel).
  static DensifyConfig with_level(DensifyConfig c, int width) {
    c.match_level = resolved_match_level(c, width);
    return c;
  }

  const DensifyConfig config;
  const PinholeCamera frame_camera;  // the frames' camera
  const PinholeCamera pair_camera;   // the camera of the images pairs read (frame_camera resized by image_scale)
  // The camera of the depth maps and of fusion: pair_camera on pyramid level match_level (the
  // level pairs match on; their matches are refined on pair_camera's images).
  const PinholeCamera camera;
  const std::shared_ptr<const RayTable> rays;       // of `camera`
  const std::shared_ptr<const RayTable> pair_rays;  // of pair_camera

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
  // Those of them whose pairs were only triangulated again (a depth change of a fraction of a
  // percent): only their own check is redone, not their neighbours' (whose consistency tolerance
  // is several times larger); otherwise local BA's nudges re-fused whole neighbourhoods.
  std::set<KeyframeId> depth_only;
  // Keyframes whose points have reached the fused cloud once (their lag is in stats.cloud_lag_ms),
  // and of those, the ones a finished hook run has post-processed (stats.published_lag_ms).
  std::set<KeyframeId> in_cloud, published;
  // When the hook last ended (or the densifier started, or was reset): its cloud's age.
  std::chrono::steady_clock::time_point last_hook_end = std::chrono::steady_clock::now();
  bool hook_forced = false;  // the running hook started while pairs waited: new pairs do not interrupt it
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

  // The background threads, in an arena of their own at background priority (densifier.hpp).
  std::unique_ptr<StageThreads> threads;

  // With image_scale < 1 or match_level > 0: each keyframe's frame resized once (pair_camera's
  // size, for its pairs) and taken down the pyramid once (camera's size, for its fusion), keyed by
  // the frame they were made from (kept alive with them); dropped with the keyframe.
  // Lock order: mutex before frames_mutex.
  struct DerivedFrames {
    FrameDataPtr source, working, level;
  };
  mutable std::mutex frames_mutex;
  mutable std::map<const FrameData*, DerivedFrames> derived_frames;

  // The frame as pairs read it (pair_camera's size). A frame of another size than the camera's
  // is passed on as it is, for densify_pair to report.
  FrameDataPtr working_frame(const FrameDataPtr& f) const { return derived(f, false); }
  // The frame as fusion reads it (camera's size: colours, valid mask).
  FrameDataPtr depth_frame(const FrameDataPtr& f) const { return derived(f, true); }
  FrameDataPtr derived(const FrameDataPtr& f, bool level) const {
    const bool resize = pair_camera.width() != frame_camera.width() || pair_camera.height() != frame_camera.height();
    if (!f || f->gray.empty() || (!resize && (!level || config.match_level == 0)) ||
        f->gray.cols != frame_camera.width() || f->gray.rows != frame_camera.height())
      return f;
    // Computed outside frames_mutex (two threads may both compute one; the first stored wins), so
    // that the mapping thread's keep_frames_of() never waits for a niced thread's image work.
    FrameDataPtr working, lev;
    {
      std::lock_guard lock(frames_mutex);
      const auto it = derived_frames.find(f.get());
      if (it != derived_frames.end()) {
        working = it->second.working;
        lev = it->second.level;
      }
    }
    if (!working)
      working =
          resize ? std::make_shared<const FrameData>(resized_frame(*f, pair_camera.width(), pair_camera.height())) : f;
    if (level && !lev)
      lev = config.match_level > 0 ? std::make_shared<const FrameData>(pyramid_frame(*working, config.match_level))
                                   : working;
    std::lock_guard lock(frames_mutex);
    DerivedFrames& d = derived_frames[f.get()];
    d.source = f;
    if (!d.working) d.working = working;
    if (lev && !d.level) d.level = lev;
    return level ? d.level : d.working;
  }
  void keep_frames_of(const MapSnapshot& s) {
    std::set<const FrameData*> live;
    for (const auto& [id, kf] : s.keyframes) live.insert(kf.frame.get());
    std::lock_guard lock(frames_mutex);
    std::erase_if(derived_frames, [&](const auto& e) { return !live.count(e.first); });
  }

  // The pair results of maps the active map replaced, oldest first (at most kShelvedMaps): the
  // atlas keeps such maps, tracking may go back to one, and local mapping may merge one into the
  // active map (MapSnapshot::merges). Either way their pairs come back from here instead of being
  // densified again; their fusion is redone (a keyframe's fusion costs a fraction of its pairs').
  struct ShelvedMap {
    std::uint64_t map_id = 0;
    std::map<PairKey, PairRecordPtr> done;
    std::map<KeyframeId, KeyframeState> keyframes;
    std::set<KeyframeId> in_cloud, published;
  };
  std::deque<ShelvedMap> shelf;

  // The snapshots now come from map `map_id`: the current map's results go to the shelf, and
  // those of `map_id` come back from it if it has them. The run's statistics carry on.
  void switch_map_locked(std::uint64_t map_id);
  // The pairs of shelved maps that `s` says were merged into it (MapSnapshot::merges), carried
  // over to the keyframes' ids in `s` and to its scale, with their keyframes' settled state.
  void carry_merges_locked(const MapSnapshot& s);

  // The current map's state. `map_switch`: the run's statistics and the shelf stay (reset()
  // clears them too).
  void forget_locked(bool map_switch = false) {
    ++generation;
    latest.reset();
    keyframes.clear();
    graph = {};
    done.clear();
    pending.clear();
    queued.clear();
    dirty.clear();
    depth_only.clear();
    in_cloud.clear();
    published.clear();
    last_hook_end = std::chrono::steady_clock::now();
    fusion_reset = true;
    if (!map_switch) {
      stats = {};
      shelf.clear();
    }
  }

  void queue_locked(const PairKey& k) {
    if (queued.count(k) || running.count(k)) return;
    queued.insert(k);
    pending.push_back(k);
  }

  // Whether `k` is an edge of the current graph (its edges are sorted by (first, second)).
  bool in_graph_locked(const PairKey& k) const {
    return std::binary_search(graph.edges.begin(), graph.edges.end(), GraphEdge{k.first, k.second},
                              [](const GraphEdge& a, const GraphEdge& b) {
                                return std::pair(a.first, a.second) < std::pair(b.first, b.second);
                              });
  }

  // What a done pair needs after its keyframes' poses changed: nothing, its samples triangulated
  // again (the relative pose moved by a fraction of a pixel: the matches hold), or densifying again.
  enum class PairUpdate { kNone, kRetriangulate, kRedensify };
  PairUpdate update_needed(const PairRecord& r, const MapSnapshot& s, const PairKey& k) const {
    const auto* a = s.keyframe(k.first);
    const auto* b = s.keyframe(k.second);
    if (!a || !b) return PairUpdate::kNone;
    const SE3d now = b->T_w_c.inverse() * a->T_w_c;
    const auto beyond = [&](const SE3d& then, double motion, double angle_deg) {
      return (now.translation() - then.translation()).norm() > motion * then.translation().norm() ||
             rotation_deg(now.linear(), then.linear()) > angle_deg;
    };
    if (beyond(r.T_w_second_matched.inverse() * r.T_w_first_matched, kRedensifyMotion, kRedensifyAngleDeg))
      return PairUpdate::kRedensify;
    // A pair that gave no sample has nothing to triangulate: it waits for the re-densification bounds.
    if (r.retriangulable() && beyond(r.T_w_second.inverse() * r.T_w_first, kRetriangulateMotion, kRetriangulateAngleDeg))
      return PairUpdate::kRetriangulate;
    return PairUpdate::kNone;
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
      if (d != done.end() && update_needed(*d->second, *latest, k) == PairUpdate::kNone) continue;
      queue_locked(k);
    }
  }

  void start_threads() {
    threads = std::make_unique<StageThreads>(
        "densifier", StageThreadOptions{config.threads, config.background_nice, true}, [this] { background_loop(); });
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
    threads.reset();  // joins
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
      if (d != done.end() && update_needed(*d->second, *latest, k) == PairUpdate::kNone) continue;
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
  // thread: its cloud is superseded by the next pair anyway, and started beside a pair it takes one
  // of the two cores for a whole update, so that in a real-time sweep the pairs fall behind
  // (docs/dense.md, "Incremental post-processing").
  // Except when its cloud is older than update_max_age_ms: a sweep that outpaces the pairs would
  // otherwise see no growing cloud at all until finish().
  bool hook_ready_locked() const {
    return hook_waiting_locked() && in_pair == 0 && (pending.empty() || hook_stale_locked());
  }
  bool hook_stale_locked() const {
    return config.update_max_age_ms > 0 &&
           std::chrono::steady_clock::now() - last_hook_end >= std::chrono::milliseconds(config.update_max_age_ms);
  }

  // One background thread: a pair, then the fusion update; the hook once nothing is waiting.
  void background_loop();
  // The published lag (stats.published_lag_ms) of those of `ids` not published yet, now.
  void record_published_locked(const std::vector<KeyframeId>& ids) {
    const auto now = std::chrono::steady_clock::now();
    for (KeyframeId id : ids) {
      const auto st = keyframes.find(id);
      if (st == keyframes.end() || !published.insert(id).second) continue;
      stats.published_lag_ms.push_back(std::chrono::duration<double, std::milli>(now - st->second.arrived).count());
    }
  }

  void wake_locked() {
    if (background_work_locked()) wake.notify_all();
  }

  PairRecordPtr run_pair(const PairKey& k, const MapSnapshot& s, const Matcher& m) const;
  // `old`'s matches triangulated at the snapshot's poses (retriangulate_samples()).
  PairRecordPtr retriangulate(const PairRecord& old, const PairKey& k, const MapSnapshot& s) const;

  // Runs one pair with the newest snapshot and matcher and stores the result, unless a result that
  // started later is stored already (finish() may redo a pair the background thread is still on).
  bool process(const PairKey& k);

  // Brings the fusion up to date with the stored pair results and the current poses: new depth
  // maps for keyframes whose pairs changed, then the consistency check and voxel contribution of
  // every keyframe whose depth map, neighbours' depth maps or pose changed. A keyframe is only
  // checked once its neighbourhood's pairs are all done (or when `all`), so that in incremental
  // mode each keyframe is fused about once.
  // Returns the number of keyframes whose contribution was redone. `poses`: also follow keyframes
  // that only moved (the background defers that while pairs are waiting: in a SLAM run the local
  // BA window moves a dozen keyframes per snapshot, and re-binning them after every pair would cost
  // more than the pairs). A keyframe that only moved is re-binned with its stored consistent
  // points; its neighbours' consistency checks are not redone for it (a move below the
  // re-densification bounds changes them by far less than their tolerance).
  std::size_t update_fusion(bool all = false, bool poses = true);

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

}  // namespace qdslam
