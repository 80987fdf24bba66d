// Featureless depth propagation (§II-E), best-first as in Stoyanov et al. (MICCAI 2010): seeds
// sit in a priority queue by score; the popped match (m, m') tries every pixel u of its
// propagation_window neighbourhood in the reference image (offsets up to propagation_window / 2,
// so the paper's 6 x 6 becomes the 7 x 7 centred on m), looking for u' among the pixels of the
// 3 x 3 block around u + (m' - m) that satisfy ||(u - u') - (m - m')|| <= beta and lie on u's
// epipolar line (within kLineTolerancePx, the line linearised at m's depth). The best of them is
// accepted when its score exceeds tau and it passes finish_match() (sub-pixel, triangulation,
// depth, parallax). Pixels whose window cannot pin a match along the line (WindowTexture) are not
// tried: there the disparity would drift. Every pixel of either image is matched at most once;
// accepted matches go back into the queue until it is empty.
#pragma once

#include <cstddef>
#include <vector>

#include "core/dense/pair_context.hpp"

namespace qdslam {

// A reference pixel that failed this many times is not tried again: low-texture pixels at the
// rim of a matched region would otherwise be re-scored by every seed around them.
inline constexpr int kMaxPropagationTries = 4;

struct PropagationResult {
  std::vector<PixelMatch> matches;  // the seeds that were kept, then the propagated matches
  std::size_t seeds = 0;            // seeds kept (duplicates of a pixel dropped)
  std::size_t propagated = 0;       // matches added by propagation
  RejectCounts counts;              // of the propagation candidates
};

// `seeds` may hold several matches of one pixel; the best-scoring one is kept.
PropagationResult propagate(const PairContext& ctx, std::vector<PixelMatch> seeds);

}  // namespace qdslam
