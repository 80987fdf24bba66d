// The incremental densifier: settling of keyframes, pair scheduling on TBB, per-pair results and
// the additive fusion (see densifier.hpp for the policy).
#include "core/dense/densifier.hpp"

#include <tbb/parallel_for.h>
#include <tbb/task_group.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <deque>
#include <map>
#include <mutex>
#include <set>

#include "core/dense/fusion.hpp"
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
};
using PairRecordPtr = std::shared_ptr<const PairRecord>;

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

}  // namespace

struct Densifier::Impl {
  Impl(const DensifyConfig& c, const PinholeCamera& cam, std::shared_ptr<const Matcher> m)
      : config(c), camera(cam), rays(std::make_shared<const RayTable>(cam)), matcher(std::move(m)) {}

  const DensifyConfig config;
  const PinholeCamera camera;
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
  std::set<KeyframeId> dirty;  // keyframes whose depth map must be rebuilt (their pairs changed)
  bool fusion_reset = false;
  bool fusion_needed = false;  // poses or keyframes changed: the background refreshes the cloud
  int workers = 0;
  bool cancel = false;
  DensifyStats stats;

  mutable std::mutex fusion_mutex;  // guards the fusion state below
  std::unique_ptr<VoxelCloud> voxels;
  std::map<KeyframeId, FusedKeyframe> fused;
  std::set<KeyframeId> recheck;  // keyframes whose consistency / contribution must be redone
  mutable PointCloud cached;
  mutable bool cache_valid = false;
  std::atomic<std::size_t> points{0};

  tbb::task_group group;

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

  void spawn_locked() {
    while (!cancel && workers < kMaxBackgroundWorkers &&
           (static_cast<std::size_t>(workers) < pending.size() || (fusion_needed && workers == 0))) {
      ++workers;
      group.run([this] { worker(); });
    }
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
    PairInput in{.gray_first = a->frame->gray,
                 .valid_first = a->frame->valid_mask,
                 .color_first = a->frame->color,
                 .gray_second = b->frame->gray,
                 .valid_second = b->frame->valid_mask,
                 .cam_first = camera,
                 .cam_second = camera,
                 .T_second_first = b->T_w_c.inverse() * a->T_w_c,
                 .features_first = {},
                 .known_points_first = {},
                 .median_depth = 0.0,
                 .rays_first = rays,
                 .rays_second = rays,
                 .build_cloud = false};
    const SE3d T_a_w = a->T_w_c.inverse();
    const auto& kps = a->frame->keypoints;
    for (std::size_t i = 0; i < kps.size(); ++i) {
      const LandmarkId id = i < a->landmarks.size() ? a->landmarks[i] : kNoId;
      const auto* lm = id == kNoId ? nullptr : s.landmark(id);
      if (lm)
        in.known_points_first.push_back(T_a_w * lm->p_w);
      else
        in.features_first.push_back(kps[i]);
    }
    // The paper bounds the segment with the median depth of the second keyframe's map points.
    in.median_depth = keyframe_median_depth(s, *b).value_or(0.0);
    PairResult r = densify_pair(in, config, m);
    rec->samples = std::move(r.samples);
    rec->seeds = r.seeds;
    rec->propagated = r.propagated;
    rec->feature_ms = r.feature_ms;
    rec->propagation_ms = r.propagation_ms;
    rec->reason = r.reason.empty() ? std::string() : "pair " + std::to_string(k.first) + "-" + std::to_string(k.second) + ": " + r.reason;
    return rec;
  }

  // Runs one pair with the newest snapshot and matcher and stores the result.
  void process(const PairKey& k) {
    MapSnapshotPtr snap;
    std::shared_ptr<const Matcher> m;
    std::uint64_t gen = 0;
    {
      std::lock_guard lock(mutex);
      snap = latest;
      m = matcher;
      gen = generation;
    }
    if (!snap || !m) return;
    PairRecordPtr rec = run_pair(k, *snap, *m);
    std::lock_guard lock(mutex);
    if (gen != generation || !latest || !latest->keyframe(k.first) || !latest->keyframe(k.second)) return;
    done[k] = rec;
    dirty.insert(k.first);
    stats.seeds += rec->seeds;
    stats.propagated += rec->propagated;
    stats.feature_ms += rec->feature_ms;
    stats.propagation_ms += rec->propagation_ms;
    if (!rec->reason.empty()) stats.last_reason = rec->reason;
  }

  void worker() {
    for (;;) {
      PairKey k;
      bool have_pair = false;
      {
        std::lock_guard lock(mutex);
        if (cancel || (pending.empty() && !fusion_needed)) {
          --workers;
          return;
        }
        if (!pending.empty()) {
          k = pending.front();
          pending.pop_front();
          queued.erase(k);
          running.insert(k);
          have_pair = true;
        }
        fusion_needed = false;
      }
      if (have_pair) {
        process(k);
        std::lock_guard lock(mutex);
        running.erase(k);
      }
      update_fusion();
    }
  }

  // Brings the fusion up to date with the stored pair results and the current poses: new depth
  // maps for keyframes whose pairs changed, then the consistency check and voxel contribution of
  // every keyframe whose depth map, neighbours' depth maps or pose changed. A keyframe is only
  // checked once its neighbourhood's pairs are all done (or when `all`), so that in incremental
  // mode each keyframe is fused about once.
  void update_fusion(bool all = false) {
    std::lock_guard flock(fusion_mutex);
    const auto t0 = std::chrono::steady_clock::now();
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
        cache_valid = false;
        fusion_reset = false;
      }
      if (!latest) return;
      if (!voxels) {
        std::vector<double> depths;
        for (const auto& [id, st] : keyframes)
          if (st.median_depth > 0.0) depths.push_back(st.median_depth);
        if (depths.empty()) return;  // nothing can have been densified yet
        std::nth_element(depths.begin(), depths.begin() + static_cast<std::ptrdiff_t>(depths.size() / 2), depths.end());
        voxels = std::make_unique<VoxelCloud>(kVoxelFootprints * depths[depths.size() / 2] / camera.intrinsics().fx);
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
        if (f.contributed && moved(f.T_w_c, kf->T_w_c, st == keyframes.end() ? 0.0 : st->second.median_depth))
          recheck.insert(id);
      }
      for (const auto& [id, kf] : latest->keyframes) views[id] = {kf.T_w_c, kf.frame};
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
    // Consistency and binning in parallel (reads the depth maps only), then the voxel updates.
    std::vector<VoxelCloud::Contribution> binned(ready.size());
    std::vector<bool> has(ready.size(), false);
    tbb::parallel_for(std::size_t{0}, ready.size(), [&](std::size_t i) {
      const KeyframeId id = ready[i];
      const auto fit = fused.find(id);
      if (fit == fused.end()) return;
      const FusedKeyframe& f = fit->second;
      const auto& [T_w_c, frame] = views.at(id);
      if (!f.depth || !T_w_c.matrix().allFinite()) return;
      const DepthView ref{f.depth.get(), rays.get(), &camera, T_w_c};
      std::vector<DepthView> others;
      for (KeyframeId n : neighbourhood(id)) {
        const auto fn = fused.find(n);
        const auto vn = views.find(n);
        if (fn != fused.end() && fn->second.depth && vn != views.end() && vn->second.first.matrix().allFinite())
          others.push_back({fn->second.depth.get(), rays.get(), &camera, vn->second.first});
      }
      const std::vector<ConsistentPoint> pts = consistent_points(ref, others);
      KeyframeSurface surf;
      surf.points = pts;
      surf.depth = f.depth.get();
      surf.rays = rays.get();
      surf.T_w_c = T_w_c;
      if (frame && frame->color.size() == frame->gray.size()) surf.color = frame->color;
      if (frame) surf.gray = frame->gray;
      binned[i] = voxels->contribution(surf);
      has[i] = true;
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
      f.contributed = true;
      f.T_w_c = views.at(ready[i]).first;
    }
    cache_valid = false;
    points = voxels->size();
    const double ms = ms_since(t0);
    std::lock_guard lock(mutex);
    stats.fusion_ms += ms;
  }

  void wait_idle() { group.wait(); }
};

Densifier::Densifier(const DensifyConfig& config, const PinholeCamera& camera, std::shared_ptr<const Matcher> matcher) {
  config.check();
  if (!matcher) throw InputError("Densifier: no matcher given");
  impl_ = std::make_unique<Impl>(config, camera, std::move(matcher));
}

Densifier::~Densifier() {
  {
    std::lock_guard lock(impl_->mutex);
    impl_->cancel = true;
    impl_->pending.clear();
    impl_->queued.clear();
  }
  impl_->wait_idle();
}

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
  d.spawn_locked();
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
  d.wait_idle();
  std::vector<PairKey> todo;
  {
    std::lock_guard lock(d.mutex);
    d.schedule_locked(true);
    todo.assign(d.pending.begin(), d.pending.end());
    for (const PairKey& k : todo) d.running.insert(k);
    d.pending.clear();
    d.queued.clear();
  }
  tbb::parallel_for(std::size_t{0}, todo.size(), [&](std::size_t i) { d.process(todo[i]); }, tbb::simple_partitioner());
  {
    std::lock_guard lock(d.mutex);
    for (const PairKey& k : todo) d.running.erase(k);
  }
  d.update_fusion(true);
  return cloud();
}

void Densifier::set_matcher(std::shared_ptr<const Matcher> m) {
  if (!m) throw InputError("Densifier::set_matcher: no matcher given");
  std::lock_guard lock(impl_->mutex);
  impl_->matcher = std::move(m);
}

void Densifier::reset() {
  {
    std::lock_guard lock(impl_->mutex);
    impl_->cancel = true;
  }
  impl_->wait_idle();
  {
    std::lock_guard lock(impl_->mutex);
    impl_->forget_locked();
    impl_->cancel = false;
  }
  impl_->update_fusion();
  std::lock_guard flock(impl_->fusion_mutex);
  impl_->cached = {};
  impl_->cache_valid = true;
  impl_->points = 0;
}

DensifyStats Densifier::stats() const {
  std::lock_guard lock(impl_->mutex);
  DensifyStats s = impl_->stats;
  s.pairs_done = impl_->done.size();
  s.pairs_pending = impl_->pending.size() + impl_->running.size();
  s.pairs_failed = 0;
  for (const auto& [k, r] : impl_->done)
    if (r->samples.empty()) ++s.pairs_failed;
  s.points = impl_->points;
  return s;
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
