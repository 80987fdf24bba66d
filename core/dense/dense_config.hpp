// Quasi-dense reconstruction parameters. Defaults are the paper's Table I:
// alpha = [0.05, 0.09], N = 19, tau = 0.3, gamma = [2.14 deg, 90 deg], beta = 1.5, rho = 4, kappa = 40, eta = 40.
#pragma once

#include <string>

#include "core/base/config.hpp"

namespace qdslam {

// Fusion's multi-view consistency (fusion.hpp): a neighbouring keyframe's depth agrees with a
// point within this relative difference; where at least kMinAgreeingViews neighbouring depth maps
// observe a point, that many must agree (where fewer observe it, all of them).
// Chosen on the default synthetic sweep (docs/dense.md, "Fusion"): the loosest rule that meets the
// accuracy target with SLAM poses; tighter bounds cost coverage and points for little accuracy.
inline constexpr double kConsistencyRelative = 0.0035;
inline constexpr int kMinAgreeingViews = 3;
// The same check in units of the depths' own standard deviations (fusion.hpp): a neighbour agrees
// within this many predicted, noise-scaled sigmas of the difference, i.e. about a third of the
// spread the keyframe's differences show. Chosen on the clean synthetic sweep with SLAM poses (the
// accuracy of the fixed bound) and the real sinus sequence (six times its points); a noisier
// recording's bound widens with its noise (docs/dense.md, "Uncertainty-driven fusion").
// 0 = the fixed relative bound above.
inline constexpr double kConsistencySigmas = 0.35;

// DensifyConfig::match_level's automatic choice (-1): frames at most kAutoFullSizeMaxWidth wide
// match at full size, wider ones on the coarsest pyramid level at least kAutoMatchMinWidth wide
// (1280x720 and 1920x1080: level 2). Why: on the 640x480 synthetic sweep, matched on its 320x240
// level with the 19 px window, about 1 % of the points are gross outliers; on HD video (the
// clinical preset, the real sinus recording) the 320 and 480 px levels are both the most accurate
// and the cheapest of levels 0-2 (the noise and compression of the video average out, the
// refinement restores the precision), for fewer points and a little less coverage (the figures:
// docs/dense.md, "Coarse to fine").
inline constexpr int kAutoMatchLevel = -1;
inline constexpr int kAutoFullSizeMaxWidth = 640;
inline constexpr int kAutoMatchMinWidth = 320;

// Keyframe neighbourhood graph (§II-C) and the pair matching (§II-D, §II-E).
struct DensifyConfig {
  bool enabled = true;
  // Edge (i, j) when baseline / median scene depth lies in [alpha_min, alpha_max].
  double alpha_min = 0.05;
  double alpha_max = 0.09;
  int max_neighbours = 3;           // best neighbours per keyframe: keeps G sparse, O(#keyframes) edges
  // Keyframes closer than this (baseline / median depth) to an earlier keyframe of the graph,
  // looking the same way, are left out of it: they would densify nearly the same view again
  // (neighbourhood_graph.hpp). 0 = every keyframe.
  double reference_spacing = 0.0;
  int window = 19;                  // N: NCC window side (px), odd
  double tau = 0.3;                 // minimum matching score
  double parallax_min_deg = 2.14;   // gamma_0
  double parallax_max_deg = 90.0;   // gamma_1
  double epipolar_band_px = 10.0;   // margin around the epipolar segment
  double depth_min_factor = 0.5;    // segment from median/2 ...
  double depth_max_factor = 2.0;    // ... to 2 x median depth of j's visible points
  int propagation_window = 6;       // neighbourhood of a seed, 6 x 6 in the paper
  double beta = 1.5;                // disparity smoothness bound (px)
  std::string matcher = "ncc";      // plugin name
  StringMap matcher_params;         // the matcher plugin's own parameters (qdslam-plugins lists them)
  int threads = 1;                  // background densification threads (own TBB arena)
  int background_nice = 10;         // nice increment of those threads: below tracking's priority
  // While pairs wait, the update hook (the growing cloud's post-processing) still runs once its
  // last run ended this long ago (0 = only when no pair waits).
  int update_max_age_ms = 2000;
  double voxel_footprints = 2.0;    // fused voxel edge in pixel footprints: ~ the paper's point count
  // Match on this level of the image pyramid, refine at full size (0 = match at full size;
  // kAutoMatchLevel: chosen by the frame width, resolved_match_level()).
  int match_level = -1;
  double image_scale = 1.0;         // densify the keyframe images resized by this factor (pixel parameters apply there)
  bool speculative = true;          // idle background: densify nearly settled pairs ahead of time
  // Not in the paper (subpixel_refine.hpp, window_texture.hpp):
  bool subpixel_refine = true;        // warped-window sub-pixel refinement of every match
  int refine_window = 13;             // its window side (px, odd)
  int refine_stride = 2;              // it samples every refine_stride-th row (column) across the epipolar line
  double max_disparity_std_px = 0.2;  // texture test bound (px)
  double consistency_sigmas = kConsistencySigmas;      // fusion: a neighbour's depth agrees within this many sigmas
  double consistency_relative = kConsistencyRelative;  // fusion: ... or, with consistency_sigmas 0, within this x depth
  int consistency_min_agreeing = kMinAgreeingViews;    // fusion: agreeing neighbours a point needs where that many observe it
  // Fusion: a keyframe's points whose sigma / depth exceeds this many times the median of its points'
  // are dropped before hole filling (0 = none). A point's error grows with its predicted sigma, and
  // the holes the worst leave are filled from surer neighbours. Chosen on the clinical and clean
  // presets and the real sinus sequence (docs/dense.md, "Uncertainty-driven fusion").
  double max_sigma_ratio = 2.0;
  // Hole filling (hole_fill.hpp): enclosed holes of a keyframe's consistent depth are interpolated.
  bool fill_holes = true;
  double fill_radius_px = 96.0;      // support is looked for within this distance of a hole (px)
  int fill_min_sectors = 6;          // of 8 directions around a hole that must hold support
  double fill_max_residual = 0.0035; // weighted RMS relative depth residual of the support to its fitted surface

  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "densify keyframe pairs");
    v("alpha_min", alpha_min, "alpha_0: minimum baseline / median depth of a pair", in_range(0.0, 10.0));
    v("alpha_max", alpha_max, "alpha_1: maximum baseline / median depth of a pair", in_range(0.0, 10.0));
    v("max_neighbours", max_neighbours, "pairs per keyframe in the neighbourhood graph", in_range(1, 20));
    v("reference_spacing", reference_spacing,
      "leave keyframes out of the graph that are closer than this (baseline / median depth) to an earlier graph "
      "keyframe looking the same way (0 = use every keyframe)",
      in_range(0.0, 1.0));
    v("window", window, "N: matching window side (px, odd)", in_range(3, 51));
    v("tau", tau, "tau: minimum matching score", in_range(-1.0, 1.0));
    v("parallax_min_deg", parallax_min_deg, "gamma_0: minimum parallax (deg)", in_range(0.0, 180.0));
    v("parallax_max_deg", parallax_max_deg, "gamma_1: maximum parallax (deg)", in_range(0.0, 180.0));
    v("epipolar_band_px", epipolar_band_px, "search margin around the epipolar segment (px)", in_range(0.0, 100.0));
    v("depth_min_factor", depth_min_factor, "near end of the segment, x median depth", in_range(0.01, 1.0));
    v("depth_max_factor", depth_max_factor, "far end of the segment, x median depth", in_range(1.0, 100.0));
    v("propagation_window", propagation_window, "seed neighbourhood in propagation (px)", in_range(1, 25));
    v("beta", beta, "beta: disparity smoothness bound (px)", in_range(0.0, 20.0));
    v("matcher", matcher, "matcher plugin name");
    v("matcher_params", matcher_params, "matcher plugin parameters, key: value (qdslam-plugins lists them)");
    v("threads", threads, "background densification threads (a TBB arena of their own)", in_range(1, 64));
    v("background_nice", background_nice, "nice increment of the background threads (0 = tracking's priority)",
      in_range(0, 19));
    v("update_max_age_ms", update_max_age_ms,
      "while pairs wait, the growing cloud is still post-processed (and published) once its last update is this "
      "old (ms; 0 = only when no pair waits)",
      in_range(0, 600000));
    v("voxel_footprints", voxel_footprints, "fused voxel edge in pixel footprints at the median depth",
      in_range(0.25, 20.0));
    v("image_scale", image_scale,
      "densify the keyframe images resized by this factor (1 = full size; 0.5: pairs ~4x faster, ~1/4 the points; "
      "the pixel parameters above apply to the resized images)",
      in_range(0.1, 1.0));
    v("match_level", match_level,
      "coarse to fine: feature search and propagation on this level of the image pyramid (each level halves the "
      "size; window, band, beta and propagation_window are pixels of the level), the sub-pixel refinement at full "
      "size (refine_window, fill_radius_px: full-size pixels); depth maps and fusion on the level (0 = all at full "
      "size; "
      "-1 = by the frame width: up to 640 px at full size, wider frames on the coarsest level at least 320 px wide, "
      "e.g. 1280x720 and 1920x1080 on level 2)",
      in_range(-1, 3));
    v("speculative", speculative,
      "with nothing settled to do, densify pairs whose keyframes held still for one snapshot (redone if they move)");
    v("subpixel_refine", subpixel_refine, "refine every match with a window warped to the local surface plane");
    v("refine_window", refine_window, "window side of that refinement (px, odd)", in_range(3, 51));
    v("refine_stride", refine_stride, "the refinement samples every n-th window row (column) across the epipolar line (1 = all)", in_range(1, 8));
    v("max_disparity_std_px", max_disparity_std_px,
      "texture test: largest noise-predicted disparity error along the epipolar line (px) a window may have",
      in_range(0.0, 100.0));
    v("consistency_sigmas", consistency_sigmas,
      "fusion: a neighbouring keyframe's depth agrees with a point within this many standard deviations of their "
      "difference (predicted from each pair's geometry, scaled by the noise each keyframe shows); 0 = use consistency_relative",
      in_range(0.0, 20.0));
    v("consistency_relative", consistency_relative,
      "fusion with consistency_sigmas 0: a neighbouring keyframe's depth agrees with a point within this fraction of "
      "its depth",
      in_range(0.001, 0.5));
    v("max_sigma_ratio", max_sigma_ratio,
      "fusion: a keyframe's points whose relative standard deviation exceeds this many times the median of its "
      "points' are dropped (0 = none)",
      in_range(0.0, 100.0));
    v("consistency_min_agreeing", consistency_min_agreeing,
      "fusion: neighbouring keyframes that must agree with a point where at least that many observe it",
      in_range(1, 10));
    v("fill_holes", fill_holes,
      "interpolate holes (no texture, highlights) that measured surface encloses; their points are marked 'interpolated'");
    v("fill_radius_px", fill_radius_px, "hole filling: support is looked for within this distance of a hole (px)",
      in_range(8.0, 400.0));
    v("fill_min_sectors", fill_min_sectors, "hole filling: directions of 8 around a hole that must hold support",
      in_range(1, 8));
    v("fill_max_residual", fill_max_residual,
      "hole filling: largest weighted RMS relative depth residual of the support to its fitted surface",
      in_range(0.0, 0.1));
  }
  void check() const {
    if (alpha_min > alpha_max)
      throw ConfigError("config key 'alpha_min' (" + std::to_string(alpha_min) + ") must not exceed 'alpha_max' (" +
                        std::to_string(alpha_max) + ")");
    if (parallax_min_deg > parallax_max_deg)
      throw ConfigError("config key 'parallax_min_deg' (" + std::to_string(parallax_min_deg) +
                        ") must not exceed 'parallax_max_deg' (" + std::to_string(parallax_max_deg) + ")");
    if (window % 2 == 0)
      throw ConfigError("config key 'window': value " + std::to_string(window) + " must be odd");
    if (refine_window % 2 == 0)
      throw ConfigError("config key 'refine_window': value " + std::to_string(refine_window) + " must be odd");
    if (match_level < kAutoMatchLevel || match_level > 3)
      throw ConfigError("config key 'match_level': value " + std::to_string(match_level) + " must lie in [-1, 3]");
    if (!(image_scale >= 0.1 && image_scale <= 1.0))
      throw ConfigError("config key 'image_scale': value " + std::to_string(image_scale) + " must lie in [0.1, 1]");
    if (refine_stride > refine_window / 2)
      throw ConfigError("config key 'refine_stride' (" + std::to_string(refine_stride) +
                        ") must not exceed half of 'refine_window' (" + std::to_string(refine_window) + ")");
  }
};

// The level a pair whose images (after image_scale) are `width` px wide matches on.
inline int resolved_match_level(const DensifyConfig& c, int width) {
  if (c.match_level != kAutoMatchLevel) return c.match_level;
  if (width <= kAutoFullSizeMaxWidth) return 0;
  int level = 0;
  while (level < 3 && (width + 1) / 2 >= kAutoMatchMinWidth) {
    width = (width + 1) / 2;
    ++level;
  }
  return level;
}

// Post-processing (§II-F): statistical outlier removal, then MLS denoising.
struct PostprocessConfig {
  std::string outlier_filter = "fast_sor";  // plugin name, or "none"; "sor" is PCL's (same mask, slower)
  int kappa = 40;                      // SOR neighbours
  double rho = 4.0;                    // SOR threshold in standard deviations
  std::string denoiser = "fast_mls";  // plugin name, or "none"; "mls" is PCL's
  int eta = 40;                        // MLS neighbours
  StringMap outlier_filter_params;     // the plugins' own parameters (qdslam-plugins lists them)
  StringMap denoiser_params;
  // Incremental post-processing (DenseStage): the cloud is processed in cubic tiles, each with the
  // points within `halo_voxels` around it, so that only tiles whose neighbourhood changed are redone.
  double tile_voxels = 144.0;  // tile edge in fused voxel edges; 0 = the whole cloud at once (docs/dense.md)
  double halo_voxels = 10.0;  // halo around a tile, in fused voxel edges (>= 2 kNN radii)

  template <class V>
  void visit(V& v) {
    v("outlier_filter", outlier_filter, "outlier filter plugin name (none = off)");
    v("kappa", kappa, "kappa: neighbours of the statistical outlier filter", in_range(1, 1000));
    v("rho", rho, "rho: outlier threshold in standard deviations", in_range(0.0, 100.0));
    v("denoiser", denoiser, "denoiser plugin name (none = off)");
    v("eta", eta, "eta: neighbours of the MLS plane fit", in_range(3, 1000));
    v("outlier_filter_params", outlier_filter_params,
      "outlier filter plugin parameters, key: value (qdslam-plugins lists them)");
    v("denoiser_params", denoiser_params, "denoiser plugin parameters, key: value (qdslam-plugins lists them)");
    v("tile_voxels", tile_voxels, "incremental post-processing: tile edge in fused voxel edges (0 = whole cloud)",
      in_range(0.0, 1.0e6));
    v("halo_voxels", halo_voxels, "incremental post-processing: halo around a tile in fused voxel edges",
      in_range(0.0, 1.0e6));
  }
  void check() const {
    if (tile_voxels > 0.0 && halo_voxels >= tile_voxels)
      throw ConfigError("config key 'halo_voxels' (" + std::to_string(halo_voxels) + ") must be below 'tile_voxels' (" +
                        std::to_string(tile_voxels) + ")");
  }
};

}  // namespace qdslam
