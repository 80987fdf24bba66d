// The quasi-dense densifier (§II-C..§II-E plus fusion): densify_pair() is the stereo step of one
// keyframe pair; Densifier runs it incrementally in the background as the SLAM map grows and keeps
// the fused cloud; densify_map_batch() does a whole map at once.
//
// Incremental policy (Densifier):
//  * A pair is densified once it is "settled": both keyframes were in kSettleSnapshots consecutive
//    snapshots with a pose that moved less than kSettleMotion x median depth / kSettleAngleDeg
//    (i.e. they have left the local bundle-adjustment window).
//  * Speculation (DensifyConfig::speculative): when the background has no settled pair to do, it
//    densifies a pair whose keyframes have both held still for kSpeculateSnapshots snapshots (most
//    stable first), so that at finish() only the newest keyframes' pairs are left. If they move
//    afterwards by more than the re-densification bounds below, the pair is simply redone.
//  * A settled pair whose relative pose later changes by more than kRedensifyMotion x baseline or
//    kRedensifyAngleDeg (loop closure, global BA) since it was matched is densified again. A
//    smaller change beyond kRetriangulateMotion x baseline or kRetriangulateAngleDeg (local BA
//    still nudging the keyframes: 0.01 deg is ~0.1 px of disparity at 640 px, ~0.2 % of depth for a
//    typical pair) keeps the pair's matches and triangulates them again at the new poses
//    (retriangulate_samples(): a few ms against a pair's 150-300 ms). Below both, and when only
//    the pair's absolute pose changes, its points are kept in the reference keyframe's frame and
//    simply follow the keyframe (the fusion re-adds that keyframe at its new pose).
//  * Results are kept per pair while the pair is an edge of the graph: a pair that leaves it (a
//    culled keyframe, or poses that moved its baseline ratio out of range) is dropped, so the
//    cloud is made of the pairs a batch run over the latest snapshot would densify.
//  * Maps (the atlas): pairs are only formed within a map. A snapshot of another map (a new map
//    after a loss, or tracking back in an earlier one) puts the current map's pair results on a
//    shelf (the last kShelvedMaps maps) and takes that map's back from it if it has them; the
//    fused cloud is then the new map's alone. A snapshot whose MapSnapshot::merges name a
//    shelved map takes that map's pairs over, renamed to the merged keyframes' ids and scaled by
//    the merge's scale, so that a merged map's cloud joins the active one without densifying
//    its pairs again (they are checked against the merged poses as any pose change is).
//  * Background work: `DensifyConfig::threads` dedicated threads (default 1), each running in a TBB
//    arena of that many slots all reserved for them, so no TBB worker thread (and no core that
//    tracking uses) is drawn into densification, and each thread lowered by
//    `background_nice` (setpriority on its TID): on two cores tracking keeps one core and gets the
//    other first whenever it wants it. Pending pairs are a set of graph edges (bounded by the
//    graph's O(#keyframes) size, never a growing backlog of snapshots); add_snapshot() only
//    computes the graph and queues, it never waits for densification. finish() is different: the
//    user waits for it, so it runs the remaining pairs in the caller's arena at the caller's
//    priority, in parallel, next to the background thread's last pair.
//  * Fusion (fusion.hpp) runs in the background after each pair: a keyframe's depth map is rebuilt
//    when its pairs change, and its consistency check and voxel contribution are redone once the
//    pairs of its graph neighbourhood (two hops) are all done, so it is fused about once; finish()
//    fuses whatever is left. The voxel size is fixed when the first keyframe is fused (from the
//    median depth of the keyframes then), until reset() or a new map.
//  * Memory: per keyframe a fused depth map (10 bytes per pixel) and per pair its samples
//    (12 bytes per matched pixel).
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/dense/dense_config.hpp"
#include "core/dense/dense_types.hpp"
#include "core/dense/epipolar.hpp"
#include "core/dense/held_out.hpp"
#include "core/dense/plugin_api.hpp"
#include "core/geometry/camera.hpp"
#include "core/geometry/point_cloud.hpp"
#include "core/map/map.hpp"

namespace qdslam {

inline constexpr int kSettleSnapshots = 3;
inline constexpr int kSpeculateSnapshots = 2;
inline constexpr double kSettleMotion = 1e-3;
inline constexpr double kSettleAngleDeg = 0.05;
inline constexpr double kRedensifyMotion = 0.02;
inline constexpr double kRedensifyAngleDeg = 0.1;
inline constexpr double kRetriangulateMotion = 0.002;
inline constexpr double kRetriangulateAngleDeg = 0.01;

struct DensifyStats {
  std::size_t pairs_done = 0, pairs_pending = 0, seeds = 0, propagated = 0, points = 0;
  double feature_ms = 0, propagation_ms = 0, fusion_ms = 0;  // totals
  std::size_t fusion_updates = 0, fusion_keyframes = 0;      // fusion updates, and keyframe (re)fusions in them
  std::string last_reason;
  std::size_t pairs_failed = 0;  // densified pairs that gave no point (their reason: last_reason)
  // How the background threads kept up: pairs they started on speculation, pairs densified again
  // (a pose moved past the re-densification bounds, or a speculation went stale), and their wall
  // time in pairs, in fusion updates and in the hook (post-processing).
  std::size_t pairs_speculative = 0, pairs_redone = 0;
  // Done pairs whose matches were triangulated again after a small pose change, and the time it took.
  std::size_t pairs_retriangulated = 0;
  // Densified pairs dropped because they left the graph (a culled keyframe, a baseline out of
  // range, another partner ranked better): work a batch run over the last snapshot never does.
  std::size_t pairs_dropped = 0;
  double retriangulation_ms = 0;
  double background_pair_ms = 0, background_fusion_ms = 0, background_hook_ms = 0;
  double background_cpu_ms = 0;  // CPU time of the background threads so far (pairs, fusion, hook)
  // The noise scale of the fused keyframes' consistency checks (fusion.hpp): median and largest.
  // Near 1-2 on clean images; larger on noisy, compressed or miscalibrated video, where the
  // agreement bound widened by that factor.
  double noise_scale_median = 1.0, noise_scale_max = 1.0;
  // Per keyframe whose points reached the fused cloud, in that order: the time (ms) from the first
  // snapshot that held it (after local mapping took it) to the fusion update that first put its
  // points into the cloud — how far the cloud lags the camera. Keyframes fused only by finish()
  // count with finish()'s update.
  std::vector<double> cloud_lag_ms;
  // The same to the end of the first update hook (the post-processing of the growing cloud, which
  // the server publishes) whose cloud held its points — how far the published cloud lags. Only
  // with a hook; keyframes no hook run published count with the end of finish().
  std::vector<double> published_lag_ms;
  // The lag a subscriber saw: published_lag_ms with a hook, cloud_lag_ms without one.
  const std::vector<double>& delivered_lag_ms() const {
    return published_lag_ms.empty() ? cloud_lag_ms : published_lag_ms;
  }
  std::size_t hook_runs = 0, hook_runs_forced = 0;  // hook runs, and of those run while pairs waited
  // The last finish(), step by step (wall time).
  std::size_t finish_pairs = 0;      // pairs finish() densified itself
  std::size_t finish_keyframes = 0;  // keyframes whose fusion finish() redid
  double finish_pairs_ms = 0;        // densifying them (in parallel, with the background's last pair)
  double finish_wait_ms = 0;         // then waiting for the background thread
  double finish_fusion_ms = 0;       // the last fusion update
  double finish_cloud_ms = 0;        // the fused cloud out of the voxel hash
};

// One keyframe pair's stereo input (pair mode of qdslam-densify, tests).
struct PairInput {
  cv::Mat gray_first, valid_first, color_first;  // valid: 255 = usable, empty = all usable
  cv::Mat gray_second, valid_second;
  PinholeCamera cam_first, cam_second;
  SE3d T_second_first = SE3d::Identity();  // maps first-camera points to second
  std::vector<cv::KeyPoint> features_first;         // keypoints of the first image that are not map points yet
  std::vector<Eigen::Vector3d> known_points_first;  // map points seen by both, first-camera coordinates
  double median_depth = 0;  // of the scene (the paper: of the second keyframe's map points); 0 = estimate from known points
  // Optional precomputed rays of the two cameras (RayTable); built here when null.
  std::shared_ptr<const RayTable> rays_first, rays_second;
  // With DensifyConfig::match_level > 0: the same for the cameras on that pyramid level
  // (PinholeCamera::pyramid_level); built here when null.
  std::shared_ptr<const RayTable> level_rays_first = nullptr, level_rays_second = nullptr;
  // Optional: the grey images and valid masks already on that level (the Densifier's cached
  // keyframe frames); taken down the pyramid here when the grey images are empty or of another size.
  cv::Mat level_gray_first = {}, level_valid_first = {}, level_gray_second = {}, level_valid_second = {};
  bool build_cloud = true;  // false: only `samples` (the Densifier fuses those)
};

struct PairResult {
  PointCloud cloud_first;  // in first-camera coordinates; colours, scalar "confidence" (the score); empty unless build_cloud
  std::size_t seeds = 0, propagated = 0;
  std::string reason;  // why empty, if empty
  std::vector<DepthSample> samples;  // the same points as depths of first-image pixels (same order)
  std::vector<Eigen::Vector2f> second_px;  // each sample's sub-pixel match in the second image (same order)
  double median_depth = 0.0;               // the depth range's median (what retriangulate() checks against)
  std::size_t feature_matches = 0;   // seeds that came from the epipolar search of features
  std::string summary;               // what the stages accepted and rejected, for diagnostics
  double feature_ms = 0, propagation_ms = 0;
};

// With config.match_level = L > 0 the pair is matched coarse to fine: the images, masks, cameras
// and keypoints are taken L levels down the image pyramid (cv::pyrDown), the feature search and
// propagation run there, and each match is refined at full size on the input images (the warped
// window, refine_matches()), so that its depth has the full size's precision. The result (samples,
// second_px, cloud) is on the level: sample pixels index the level's image, second_px are level
// pixels, for a depth map of the level's size.
// Never throws for bad data (degenerate pose, empty or mismatched images, no depth range, a
// matcher that throws): the result is empty with the reason.
PairResult densify_pair(const PairInput& input, const DensifyConfig& config, const Matcher& matcher);

// A densified pair's matches triangulated again with another relative pose `T_second_first` (same
// cameras): each sample's first pixel and second-image position are kept, its depth recomputed and
// checked as densify_pair() checks a match (depth range around `median_depth`, parallax, at most
// kMaxReprojectionPx from the new epipolar line); samples that fail are removed from both vectors.
// For pose changes of a fraction of a pixel, where the matches still hold: the Densifier uses it
// when local bundle adjustment nudges densified keyframes (re-matching would cost ~50x more).
// Returns the number of samples removed.
std::size_t retriangulate_samples(const PinholeCamera& camera, std::shared_ptr<const RayTable> rays,
                                  const SE3d& T_second_first, double median_depth, const DensifyConfig& config,
                                  std::vector<DepthSample>& samples, std::vector<Eigen::Vector2f>& second_px);

// The stereo input of keyframe pair (a, b) of a map snapshot, as the Densifier densifies it: a's
// keypoints that are map points become known points (seeds), the others features to search; the
// depth range is b's median map-point depth (the paper). Both keyframes must have frames.
PairInput keyframe_pair_input(const MapSnapshot& snapshot, const MapSnapshot::KeyframeView& a,
                              const MapSnapshot::KeyframeView& b, const PinholeCamera& camera,
                              std::shared_ptr<const RayTable> rays, bool with_color = true);

class Densifier {
 public:
  // Throws ConfigError if the config fails its checks.
  Densifier(const DensifyConfig& config, const PinholeCamera& camera, std::shared_ptr<const Matcher> matcher);
  ~Densifier();  // cancels pairs not started and waits for the running ones
  Densifier(const Densifier&) = delete;
  Densifier& operator=(const Densifier&) = delete;

  void add_snapshot(MapSnapshotPtr snapshot);  // non-blocking: schedules newly settled pairs in the background
  PointCloud cloud() const;                    // the current fused cloud (world frame), thread-safe
  PointCloud finish();                         // densifies everything still pending, fuses, returns
  void set_matcher(std::shared_ptr<const Matcher> m);  // used for pairs scheduled afterwards
  void reset();                                        // forget everything, shelved maps too
  DensifyStats stats() const;
  // Edge of the fusion voxels (scene units); 0 until the first keyframe was fused.
  double voxel_size() const;

  // `hook` runs on a background thread (at background priority, in the densifier's arena) after
  // the fused cloud changed and no pair is waiting, or while pairs wait once its last run ended
  // update_max_age_ms ago; `interrupt` turns true when finish(), reset()
  // or the destructor wants the thread back: the hook should then return soon. Never runs during
  // finish(). Set it before the first snapshot; the hook must not call add_snapshot / finish / reset.
  using UpdateHook = std::function<void(const std::atomic<bool>& interrupt)>;
  void set_update_hook(UpdateHook hook);

  // The held-out-view check (held_out.hpp) of `cloud` (this densifier's cloud, possibly
  // post-processed) against the depth maps of the keyframes fused so far, in the latest
  // snapshot's poses, at the working resolution; points cover a voxel's width. Thread-safe; takes
  // the fusion lock for the depth maps only. Throws InputError as held_out_check() does.
  HeldOutReport held_out_check(const PointCloud& cloud, double tolerance = kHeldOutTolerance) const;
  // The pairs of the current neighbourhood graph and the keyframes it left out, for tools.
  std::size_t graph_edges() const;
  std::vector<std::string> graph_rejections() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Densifies every edge of the snapshot's neighbourhood graph (in parallel) and fuses.
PointCloud densify_map_batch(const MapSnapshot& snapshot, const PinholeCamera& camera, const DensifyConfig& config,
                             const Matcher& matcher, DensifyStats* stats = nullptr);

}  // namespace qdslam
