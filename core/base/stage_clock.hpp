// Clocks for the stages' own timing: wall time, and per-thread CPU time (on a shared machine wall
// time also counts the time other processes hold the core, CPU time of the stage's thread does not).
#pragma once

#include <atomic>
#include <chrono>
#include <ctime>
#include <thread>

namespace qdslam {

// Wall time since `t0`, in milliseconds.
inline double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The steady clock as seconds since its epoch: a stamp that another thread of this process can
// subtract from its own reading (the latency benchmarks stamp messages with it).
inline double steady_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// A CPU clock's reading in milliseconds (0 when the clock cannot be read, e.g. its thread ended).
inline double clock_ms(clockid_t clock) {
  timespec ts{};
  if (clock_gettime(clock, &ts) != 0) return 0.0;
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

// CPU time consumed by the calling thread so far, in milliseconds.
inline double thread_cpu_ms() { return clock_ms(CLOCK_THREAD_CPUTIME_ID); }

// CPU time consumed by the whole process so far (every thread), in milliseconds.
inline double process_cpu_ms() { return clock_ms(CLOCK_PROCESS_CPUTIME_ID); }

// Splits a stage's thread CPU time into consecutive steps: each call adds the time since the
// previous call (or construction) to `into`.
class CpuLap {
 public:
  CpuLap() : t_(thread_cpu_ms()) {}
  void operator()(double& into) {
    const double now = thread_cpu_ms();
    into += now - t_;
    t_ = now;
  }
  // Starts the next step now, counting the time since the previous call nowhere.
  void restart() { t_ = thread_cpu_ms(); }

 private:
  double t_;
};

// The CPU time that parallel work handed out by one thread took on other threads (TBB's
// workers), which that thread's own CPU clock does not see: each piece of the work runs through
// run(), which times it when it runs elsewhere than on the thread that constructed this.
class OtherThreadsCpu {
 public:
  template <class F>
  void run(F&& work) {
    if (std::this_thread::get_id() == owner_) {
      work();
      return;
    }
    const double t0 = thread_cpu_ms();
    work();
    ms_.fetch_add(thread_cpu_ms() - t0, std::memory_order_relaxed);
  }
  // After the parallel work has ended (its join orders the additions before this read).
  double ms() const { return ms_.load(std::memory_order_relaxed); }

 private:
  std::thread::id owner_ = std::this_thread::get_id();
  std::atomic<double> ms_{0.0};
};

}  // namespace qdslam
