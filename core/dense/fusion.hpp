// Fusion of the pair results into one cloud, in three steps, so that the cloud holds neither N
// noisy copies of each surface patch nor the wrong depths a single pair produces in low texture:
//  1. per reference keyframe: each pair gives at most one depth per reference pixel; the samples
//     of a pixel are merged robustly (median, samples further than kMaxRelativeDepthDifference
//     from it rejected, the rest averaged; a pixel whose samples mostly disagree is dropped) into
//     the keyframe's DepthMap;
//  2. across keyframes (multi-view consistency): each pixel's point is projected into the depth
//     maps of the neighbouring keyframes. It agrees with one whose depth there is within
//     `sigmas` standard deviations of the difference of the two depths: each depth's sigma is
//     predicted by its pairs' geometry (pair_context.hpp, kMatchSigmaPx) and the keyframe's noise
//     scale is measured (below). With `sigmas` 0, or where a depth has no sigma, the bound is a
//     fixed fraction of the depth (kConsistencyRelative). A neighbour seeing a nearer surface
//     there is neutral (occlusion); a farther one contradicts it. A point is kept when
//     min(kMinAgreeingViews, observers) neighbours agree (at least one; with the default 3: every
//     observer up to three) and no more contradict it than agree;
//     unconfirmable points (no neighbour has a depth there) are kept only when the keyframe has
//     no neighbour depth map at all (two-keyframe maps, pair mode; the Densifier passes such a
//     keyframe here only while it is the only keyframe with a depth map: an isolated pair
//     beside other keyframes is left out, densifier_fusion.cpp).
//     Kept depths are averaged with the agreeing neighbours' (independent pairs: the noise drops).
//     The noise scale: a prediction from geometry is right only up to a factor that depends on
//     what it does not see (image noise and compression, a focal length known to a few per cent,
//     breathing, the texture). Per reference keyframe it is measured: the median absolute
//     difference to the neighbours' depths, in units of the predicted sigma of the difference,
//     over every observation within kConsistencyGate of the depth (a gross gate that keeps
//     occlusions and other surfaces out), divided by 0.6745 (a Gaussian's MAD). The bound, and
//     the sigma written for a point, are the scaled ones: clean images give a small scale,
//     compressed, miscalibrated video a larger one, and the bound follows the noise present;
//  3. the keyframes' consistent points, in world coordinates, are accumulated in a voxel hash
//     whose cell is about the pixel footprint (DensifyConfig::voxel_footprints pixels at the median depth), each
//     cell giving one weighted-mean point. Cell sums are additive, so a keyframe's contribution can
//     be subtracted again exactly when it is re-densified, moves (loop closure) or is culled.
// Points keep the reference keyframe's colour (its colour image, else grey), a normal from the
// neighbouring points of the same keyframe, a `confidence` (sum of the scores of the merged
// samples, i.e. mean score x support), `support` (measured samples merged), `views` (keyframes
// whose measured points fell in the cell), `interpolated` (1 where no measurement reached the
// cell and the point is the mean of samples interpolated across a hole, hole_fill.hpp; 0 else: a
// cell a measurement reached is placed by its measurements alone), `sigma` and `keyframe` (the
// keyframe that weighs most in the cell, for the held-out-view check, held_out.hpp).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/dense/dense_config.hpp"  // kConsistencyRelative, kMinAgreeingViews
#include "core/dense/dense_types.hpp"
#include "core/dense/epipolar.hpp"
#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/frame_data.hpp"  // KeyframeId

namespace qdslam {

// The cloud's per-point property naming the keyframe that created the point (VoxelSum::creator).
inline constexpr const char* kKeyframeScalar = "keyframe";
// Samples of one pixel further than this (relative to their median) from the median disagree.
inline constexpr double kMaxRelativeDepthDifference = 0.01;
// Consistency check in sigma units: only differences below this fraction of the depth enter the
// noise-scale estimate, and no bound is wider (beyond it a neighbour sees another surface).
inline constexpr double kConsistencyGate = 0.05;
// Differences below this fraction of the depth agree whatever the measured spread. A bound scaled
// by the spread keeps the same share of the differences however small they are; where the depths
// are right to a fraction of a pixel footprint (exact renderings, the clean synthetic sweep's
// well-textured surface) that share would drop good points and leave holes.
inline constexpr double kConsistencyFloor = 0.0025;
// Fewer differences than this leave the noise scale at 1 (the prediction as it is).
inline constexpr std::size_t kMinScaleSamples = 200;

// A keyframe's fused depth, one entry per pixel (row-major); depth 0 = no estimate.
struct DepthMap {
  int width = 0, height = 0;
  std::vector<float> depth;
  std::vector<float> score_sum;         // of the agreeing samples
  std::vector<std::uint16_t> support;   // agreeing samples (pairs)
  std::vector<float> sigma;             // predicted standard deviation of the depth (0 = unknown)
  std::size_t valid = 0;                // pixels with a depth

  float at(int x, int y) const {
    return depth[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)];
  }
};

// Step 1 for one reference keyframe. Each span holds one pair's samples (at most one per pixel).
DepthMap fuse_reference_depths(std::span<const std::span<const DepthSample>> pairs, int width, int height,
                               double max_relative_difference = kMaxRelativeDepthDifference);

// A keyframe's depth map placed in the world.
struct DepthView {
  const DepthMap* map = nullptr;
  const RayTable* rays = nullptr;
  const PinholeCamera* camera = nullptr;
  SE3d T_w_c = SE3d::Identity();
};

struct ConsistentPoint {
  std::uint32_t pixel = 0;
  float depth = 0.0f;          // averaged with the agreeing neighbours
  float score_sum = 0.0f;      // of every merged sample
  std::uint16_t samples = 0;   // merged samples (own pairs + agreeing neighbours' pairs)
  std::uint16_t views = 0;     // depth maps that agreed, the reference included; 0 = interpolated
  float sigma = 0.0f;          // standard deviation of `depth`, noise-scaled (0 = unknown)

  // Not measured but interpolated across a hole (hole_fill.hpp).
  bool interpolated() const { return views == 0; }
};

// Step 2: the pixels of `ref` that survive the check against `neighbours` (see the file comment).
// `sigmas` > 0: agreement within that many combined standard deviations (noise-scaled); 0: within
// `max_relative_difference` x depth. `noise_scale` (optional) receives the scale used (1 when
// not measured).
std::vector<ConsistentPoint> consistent_points(const DepthView& ref, std::span<const DepthView> neighbours,
                                               double max_relative_difference = kConsistencyRelative,
                                               int min_agreeing = kMinAgreeingViews, double sigmas = 0.0,
                                               double* noise_scale = nullptr);

// Drops the points whose relative standard deviation (sigma / depth) exceeds `ratio` times the
// median of the points' own; points of unknown sigma stay. ratio <= 0: nothing is dropped.
void drop_uncertain_points(std::vector<ConsistentPoint>& points, double ratio);

// One keyframe's points with what is needed to place and colour them.
struct KeyframeSurface {
  std::span<const ConsistentPoint> points;
  const RayTable* rays = nullptr;  // the keyframe's (its size is the image's)
  SE3d T_w_c = SE3d::Identity();
  cv::Mat color;  // BGR, or empty
  cv::Mat gray;   // used when there is no colour image; may be empty (then mid grey)
  KeyframeId id = kNoId;  // recorded as the creator of the cells it weighs most in
};

// The sums of a cell: weighted sums of its measured samples, plain sums of its interpolated ones.
struct VoxelSum {
  double weight = 0.0;
  Eigen::Vector3d weighted_point = Eigen::Vector3d::Zero();
  Eigen::Vector3f weighted_normal = Eigen::Vector3f::Zero();
  Eigen::Vector3f weighted_color = Eigen::Vector3f::Zero();
  Eigen::Vector3d interpolated_point = Eigen::Vector3d::Zero();
  Eigen::Vector3f interpolated_normal = Eigen::Vector3f::Zero();
  Eigen::Vector3f interpolated_color = Eigen::Vector3f::Zero();
  double weighted_sigma = 0.0;  // of the measured samples, with their weights
  float score_sum = 0.0f;
  std::uint32_t samples = 0;
  std::uint32_t views = 0;
  std::uint32_t interpolated = 0;  // of the samples, those interpolated across a hole
  // The keyframe whose contribution weighs most in the cell (its measured weight; an interpolated
  // contribution weighs less than any measured one): the point's `keyframe` in the cloud, which
  // the held-out-view check (held_out.hpp) leaves out when it checks that keyframe. Kept as
  // contributions come and go: removing the creator leaves the cell without one (kNoId) until a
  // keyframe is added to it again.
  KeyframeId creator = kNoId;
  double creator_weight = 0.0;

  bool measured() const { return samples > interpolated; }

  VoxelSum& operator+=(const VoxelSum& o);
  VoxelSum& operator-=(const VoxelSum& o);
};

// Step 3: the voxel hash (open addressing; cells are only ever added, emptied ones are skipped).
class VoxelCloud {
 public:
  using Contribution = std::vector<std::pair<std::uint64_t, VoxelSum>>;

  // Throws InputError unless voxel_size is positive and finite.
  explicit VoxelCloud(double voxel_size);
  double voxel_size() const { return voxel_size_; }

  // A keyframe's points binned into cells (const: keyframes can be binned in parallel).
  Contribution contribution(const KeyframeSurface& surface) const;
  // Adds binned points (once per keyframe: a keyframe counts once in a cell's `views`).
  void add(const Contribution& contribution);
  // Both; returns exactly what was added, for remove().
  Contribution add(const KeyframeSurface& surface) {
    Contribution c = contribution(surface);
    add(c);
    return c;
  }
  void remove(const Contribution& contribution);
  void clear();
  std::size_t size() const { return occupied_; }  // cells holding samples

  // One point per occupied cell, in key order: weighted mean position, colour, normal; scalars
  // confidence, support, views, interpolated, sigma (the weighted mean of its measured
  // samples' sigmas; 0 for interpolated cells and unknown sigmas) and keyframe (the cell's
  // creator; -1 when it has none).
  PointCloud cloud() const;

 private:
  static constexpr std::uint64_t kEmpty = ~std::uint64_t{0};
  std::uint64_t key(const Eigen::Vector3d& p) const;
  VoxelSum& cell(std::uint64_t key);  // inserts
  VoxelSum* find(std::uint64_t key);
  void grow();

  double voxel_size_;
  std::vector<std::uint64_t> keys_;
  std::vector<VoxelSum> sums_;
  std::size_t used_ = 0;      // slots with a key (occupied or emptied)
  std::size_t occupied_ = 0;  // slots with samples > 0
};

}  // namespace qdslam
