// The densifier's fusion update (see densifier_impl.hpp and docs/dense.md, "Fusion").
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <span>

#include "core/dense/densifier_impl.hpp"
#include "core/dense/hole_fill.hpp"

namespace qdslam {

std::size_t Densifier::Impl::update_fusion(bool all, bool poses) {
  std::lock_guard flock(fusion_mutex);
  const auto t0 = std::chrono::steady_clock::now();
  bool regridded = false;  // the voxel grid was rebuilt: every stored keyframe is re-binned now
  struct DepthWork {
    KeyframeId id = kNoId;
    std::vector<PairRecordPtr> records;
    bool neighbours = true;  // its neighbours are checked again too (not after re-triangulation alone)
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
        // Footprints of the pairs' pixels: matching on a coarser level keeps the cloud's spacing.
        voxels = std::make_unique<VoxelCloud>(config.voxel_footprints * median / pair_camera.intrinsics().fx);
        voxel_depth = median;
      }
    }
    for (KeyframeId id : dirty) {
      DepthWork w;
      w.id = id;
      w.neighbours = !depth_only.count(id);
      if (latest->keyframe(id))
        for (auto it = done.lower_bound({id, 0}); it != done.end() && it->first.first == id; ++it)
          if (latest->keyframe(it->first.second) && !it->second->samples.empty()) w.records.push_back(it->second);
      depth_work.push_back(std::move(w));
    }
    dirty.clear();
    depth_only.clear();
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
    for (const auto& [id, kf] : latest->keyframes) views[id] = {kf.T_w_c, kf.frame};
  }
  // Outside the lock: a keyframe's first pyramid frame is computed here, and the mapping thread's
  // add_snapshot() must not wait for this (niced) thread meanwhile.
  for (auto& [id, v] : views) v.second = depth_frame(v.second);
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
    if (depth_work[i].neighbours)
      for (KeyframeId n : neighbourhood(depth_work[i].id)) recheck.insert(n);
  }
  // Whether keyframe `id` has a depth map other keyframes can be checked against (and a finite pose).
  auto has_depth_view = [&](KeyframeId id) {
    const auto fn = fused.find(id);
    const auto vn = views.find(id);
    return fn != fused.end() && fn->second.depth && vn != views.end() && vn->second.first.matrix().allFinite();
  };
  // The keyframes with a depth map a check of `id` reads: its neighbourhood's, sorted.
  auto check_views = [&](KeyframeId id) {
    std::vector<KeyframeId> v;
    for (KeyframeId n : neighbourhood(id))
      if (has_depth_view(n)) v.push_back(n);
    return v;  // sorted: neighbourhood() is a std::set
  };
  // Checked against other depth maps than the graph gives now (a culled neighbour, an edge that
  // went): checked again.
  for (const auto& [id, f] : fused)
    if (f.contributed && !recheck.count(id) && check_views(id) != f.checked_with) recheck.insert(id);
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
  // A keyframe that no other depth map can confirm (its pairs form a component of the graph of
  // their own) is fused unchecked only while it is the only keyframe with a depth map (the first
  // pair of a run, a two-keyframe map). In a larger map an isolated pair is where wrong depths
  // survive: with no neighbour to disagree, a pair's gross errors (tens of millimetres, from a
  // wrong match run or a badly posed keyframe) pass the check unopposed.
  const auto with_depth =
      std::count_if(fused.begin(), fused.end(), [&](const auto& e) { return has_depth_view(e.first); });
  const bool lone_ok = with_depth <= 1;
  // Consistency and binning in parallel (reads the depth maps only), then the voxel updates.
  std::vector<VoxelCloud::Contribution> binned(ready.size());
  std::vector<std::shared_ptr<const std::vector<ConsistentPoint>>> checked(ready.size());
  // One byte per keyframe: the parallel bodies write neighbouring entries, which std::vector<bool>
  // packs into shared words (a data race ThreadSanitizer found).
  std::vector<char> has(ready.size(), 0);
  std::vector<std::vector<KeyframeId>> used(ready.size());
  std::vector<double> scales(ready.size(), 1.0);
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
      used[i] = check_views(id);
      std::vector<DepthView> others;
      for (KeyframeId n : used[i]) others.push_back({fused.at(n).depth.get(), rays.get(), &camera, views.at(n).first});
      std::vector<ConsistentPoint> pts;
      if (!others.empty() || lone_ok)
        pts = consistent_points(ref, others, config.consistency_relative, config.consistency_min_agreeing,
                                config.consistency_sigmas, &scales[i]);
      drop_uncertain_points(pts, config.max_sigma_ratio);
      if (config.fill_holes && !pts.empty()) {
        // The keyframe's instrument mask is coarse (FrameData::instrument_mask): brought to the
        // depth map's size.
        cv::Mat instrument;
        if (frame && !frame->instrument_mask.empty())
          cv::resize(frame->instrument_mask, instrument, cv::Size(rays->width(), rays->height()), 0, 0,
                     cv::INTER_NEAREST);
        const std::vector<ConsistentPoint> filled =
            fill_holes(pts, *rays, hole_fill_options(config, config.match_level), instrument);
        pts.insert(pts.end(), filled.begin(), filled.end());
      }
      checked[i] = std::make_shared<const std::vector<ConsistentPoint>>(std::move(pts));
    }
    KeyframeSurface surf;
    surf.id = id;
    surf.points = *checked[i];
    surf.rays = rays.get();
    surf.T_w_c = T_w_c;
    if (frame && frame->color.size() == frame->gray.size()) surf.color = frame->color;
    if (frame) surf.gray = frame->gray;
    binned[i] = voxels->contribution(surf);
    has[i] = 1;
  });
  std::vector<KeyframeId> arrived;  // keyframes whose points are in the cloud (for the lag)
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
    if (i < full) {
      f.checked_with = std::move(used[i]);
      f.noise_scale = scales[i];
    }
    f.contributed = true;
    f.T_w_c = views.at(ready[i]).first;
    if (f.points && !f.points->empty()) arrived.push_back(ready[i]);
  }
  cache_valid = false;
  points = voxels->size();
  std::vector<double> fused_scales;
  for (const auto& [id, f] : fused)
    if (f.contributed && f.points && !f.points->empty()) fused_scales.push_back(f.noise_scale);
  const double ms = ms_since(t0);
  std::lock_guard lock(mutex);
  if (!fused_scales.empty()) {
    auto mid = fused_scales.begin() + static_cast<std::ptrdiff_t>(fused_scales.size() / 2);
    std::nth_element(fused_scales.begin(), mid, fused_scales.end());
    stats.noise_scale_median = *mid;
    stats.noise_scale_max = *std::max_element(fused_scales.begin(), fused_scales.end());
  }
  const auto now = std::chrono::steady_clock::now();
  for (KeyframeId id : arrived) {
    const auto st = keyframes.find(id);
    if (st == keyframes.end() || !in_cloud.insert(id).second) continue;
    stats.cloud_lag_ms.push_back(std::chrono::duration<double, std::milli>(now - st->second.arrived).count());
  }
  stats.fusion_ms += ms;
  ++stats.fusion_updates;
  stats.fusion_keyframes += ready.size();
  return ready.size();
}

}  // namespace qdslam
