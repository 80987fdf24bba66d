// Sub-pixel refinement of a keyframe pair's matches with a window warped to the local surface.
//
// Why: the integer search compares square, unwarped windows. Wherever the two views see the
// window differently — a scale change (motion along the viewing direction), a slanted or curved
// surface — the disparity a window finds is the disparity of its strongest texture, not of its
// centre: beside a vessel the whole window locks onto the vessel, so the error changes sign across
// every vessel and grows with the distance from it (qdslam-dense-diag shows a median error of
// ~0.16 px on the synthetic sequence, independent of noise and of the sub-pixel phase, falling with
// the window size). The quadratic peak of finish_match() inherits that error.
//
// How: for every match, the local surface is the least-squares plane of inverse depth over the
// pair's own matches around it (neighbours whose depth is within kPlaneDepthGate of the match);
// without enough of them the surface is taken fronto-parallel. The plane induces an affine map of
// first-window offsets to the second image (by finite differences of the exact projection, so
// distortion is included); the second image is sampled bilinearly on that warped grid at offsets
// t along the epipolar line, and the ZNCC at t = -h, 0, +h (moved towards the higher side while
// the centre is not the best) gives the sub-pixel peak by a parabola. The refined position is
// triangulated again with the pair's depth and parallax checks.
//
// A match whose reference window or warped second window holds a masked pixel (a specular sparkle,
// the rim of the view) keeps its integer-search position: sampled through a highlight, the warped
// ZNCC would lock onto it (the integer search already left those pixels out).
#pragma once

#include <cstddef>
#include <opencv2/core.hpp>
#include <vector>

#include "core/dense/pair_context.hpp"

namespace qdslam {

// Neighbours enter the plane fit when their depth is within this fraction of the match's.
inline constexpr double kPlaneDepthGate = 0.05;
// Sampling step of the parabola (px along the epipolar line).
inline constexpr double kRefineStepPx = 0.5;
// A refined position further than this from the integer-search estimate is dropped (px).
inline constexpr double kMaxRefineShiftPx = 1.0;

struct RefineCounts {
  std::size_t refined = 0;
  std::size_t fronto_parallel = 0;  // refined with the fronto-parallel warp (too few neighbours)
  std::size_t dropped = 0;          // no peak, moved too far, or failed the depth / parallax checks
  std::size_t kept = 0;             // could not be refined (window leaves the image): kept unrefined
  std::size_t masked = 0;           // of those, a window that holds masked pixels (a highlight)
};

// Which implementation samples the warped windows: kAuto picks AVX2 gathers where the CPU has
// them (x86-64), else the portable vector code; kPortable forces the latter (tests compare them).
enum class RefineKernel { kAuto, kPortable };

// Refines `matches` in place; dropped matches are removed (the order of the rest is kept).
// `first`, `second`: the pair's 8-bit grey images. `leading` (optional): on entry the number of
// leading matches of interest (the seeds), on return how many of them are left. `sample_step`:
// 1 when the matches may sit on any pixel; the pyramid factor (2, 4, ...) when they were found on a
// coarser level and lie on every sample_step-th pixel only (the plane fit then reads that grid).
void refine_matches(const PairContext& ctx, const cv::Mat& first, const cv::Mat& second,
                    std::vector<PixelMatch>& matches, RefineCounts& counts, std::size_t* leading = nullptr,
                    RefineKernel kernel = RefineKernel::kAuto, int sample_step = 1);

}  // namespace qdslam
