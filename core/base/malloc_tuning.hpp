// glibc's malloc kept from giving per-frame buffers back to the kernel, for the programs that track
// or densify.
//
// Every frame allocates a few image-sized buffers (pre-processing masks, pyramid levels, OpenCV's
// blurred copies: ~1 MB each at 1280x720) and frees them, and so does every keyframe pair (its
// refinement's full-size float image and mask sums, its depth and score maps). By default glibc returns such blocks to
// the kernel (mmap'ed blocks, or a trimmed heap top), so the next frame faults them in again, page
// by page, which at 1280x720 costs as much CPU as the pre-processing's own work (docs/slam.md
// "Timing") and a third of a pair's (docs/dense.md "Cost per pair"). A fixed mmap threshold of
// 32 MB (glibc's largest) and a 128 MB trim threshold keep those blocks in the heap for reuse; the
// cost is up to 128 MB of freed memory kept per arena. QDSLAM_MALLOC_KEEP=0 turns it off.
#pragma once

#include <cstdlib>
#include <cstring>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace qdslam {

// Call at the start of main(), before threads exist. No-op where malloc is not glibc's.
inline void keep_freed_memory_for_reuse() {
  if (const char* off = std::getenv("QDSLAM_MALLOC_KEEP"); off != nullptr && std::strcmp(off, "0") == 0) return;
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
  mallopt(M_TRIM_THRESHOLD, 128 * 1024 * 1024);
#endif
}

}  // namespace qdslam
