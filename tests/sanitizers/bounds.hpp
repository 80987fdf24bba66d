// Time bounds of tests that wait on other threads or processes: a few times what the release build
// needs, and ten times that under ThreadSanitizer, which runs our code about ten times slower
// (scripts/tsan), and under AddressSanitizer, whose preset (debug-asan) is also unoptimised: a
// keyframe pair takes ~12 s there against ~0.5 s in release, and the background-densifier tests
// ran out of their 60 s. A wait that never ends still fails the test, later.
#pragma once

#include <chrono>

namespace qdslam::test {

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
inline constexpr int kSanitizerSlowdown = 10;
#else
inline constexpr int kSanitizerSlowdown = 1;
#endif

constexpr std::chrono::milliseconds bound(std::chrono::milliseconds t) { return t * kSanitizerSlowdown; }

}  // namespace qdslam::test
