// Filling of enclosed holes in a keyframe's consistent depth (not in the paper).
//
// Windows without texture (smooth tissue, a specular spot) cannot be matched: the texture test
// (window_texture.hpp) skips them, so the quasi-dense cloud has holes there, and on tissue those
// are a large share of the surface. Tissue is smooth across such holes, so a hole that measured
// surface encloses on (nearly) every side is filled by interpolation:
//  * the keyframe's consistent points are averaged in square cells (`cell_px`); a cell with
//    fewer than a quarter of its pixels measured is a hole cell, a cell with a few is support;
//  * a hole cell is filled only when support cells lie within `radius_px` in at least
//    `min_sectors` of 8 directions around it (interpolation, not extrapolation: the rim of the
//    explored area and the image border stay open);
//  * the inverse depth of the support around it is fitted, weighted by distance, with a quadric in
//    normalised image coordinates (exact for a plane, whose inverse depth is affine there); where
//    the support does not lie on one smooth surface (an occluding fold, two depth layers) the
//    weighted RMS of its relative depth residuals exceeds `max_residual` and the cell stays open;
//  * each 4x4 pixel block of the hole cell without a measured pixel gets one point at the fitted
//    depth: a quarter of the measured density (a fused voxel is 2 pixel footprints), enough for
//    the surface with far fewer points than one per 2x2 block, whose points also lie closer to
//    the ragged rim of the measured area, where interpolation is least accurate (docs/dense.md,
//    "Hole filling").
// The filled points are marked (ConsistentPoint::views == 0): in fusion a voxel a measurement
// reached ignores them, and the cloud's `interpolated` field says which points come from
// interpolation alone (docs/dense.md, "Hole filling").
#pragma once

#include <algorithm>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/dense/dense_config.hpp"
#include "core/dense/epipolar.hpp"
#include "core/dense/fusion.hpp"

namespace qdslam {

struct HoleFillOptions {
  int cell_px = 8;               // cell side (px)
  int block_px = 4;              // interpolated points: one per unmeasured block this many px square
  double radius_px = 96.0;       // support around a hole cell: within this distance (px)
  int min_sectors = 6;           // of 8 directions around the hole that must hold support
  double max_residual = 0.0035;  // weighted RMS relative depth residual of the support to its fit
  int min_cell_support = 4;      // measured pixels that make a cell support
};

// The options a densify config sets (fill_radius_px, fill_min_sectors, fill_max_residual), for
// depth maps on pyramid level `level` of the images pairs read (DensifyConfig::match_level): the
// pixel sizes are the pair images' pixels, so that the filled surface does not change with the
// level the matching ran on (a radius twice as long in the scene reaches across more curvature
// than a quadric follows, and the fit's residual bound then leaves the hole open).
inline HoleFillOptions hole_fill_options(const DensifyConfig& c, int level = 0) {
  HoleFillOptions o;
  const int f = 1 << std::max(0, level);
  o.cell_px = std::max(2, o.cell_px / f);
  o.block_px = std::max(1, o.block_px / f);
  o.radius_px = c.fill_radius_px / f;
  o.min_sectors = c.fill_min_sectors;
  o.max_residual = c.fill_max_residual;
  o.min_cell_support = std::max(1, o.min_cell_support / (f * f));
  return o;
}

// The filled points of one keyframe (depth along z of its camera, `rays` its ray table; `points`
// its consistent points, pixel = y * width + x). Returns only the new points, each with
// views == 0, samples == 1, score_sum == 0. No point is put on a pixel of `excluded` (8-bit, the
// rays' size, 255 = excluded; empty = none): an instrument covers the tissue there, and the surface
// behind it, often pushed or held by it, is not interpolated.
std::vector<ConsistentPoint> fill_holes(std::span<const ConsistentPoint> points, const RayTable& rays,
                                        const HoleFillOptions& options = {}, const cv::Mat& excluded = {});

}  // namespace qdslam
