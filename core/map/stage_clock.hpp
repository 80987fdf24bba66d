// Per-thread CPU time for the SLAM stages' own timing: on a shared machine wall time also counts
// the time other processes hold the core, CPU time of the stage's thread does not.
#pragma once

#include <ctime>

namespace qdslam {

// CPU time consumed by the calling thread so far, in milliseconds.
inline double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

}  // namespace qdslam
