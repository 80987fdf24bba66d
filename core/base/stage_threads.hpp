// The threads a threaded stage runs on. A stage owns dedicated threads rather than running as TBB
// tasks: it blocks while it waits for input, and a blocked task would hold one of the TBB workers
// that every stage's parallel loops (descriptor matching, bundle adjustment, pair densification)
// share. What a stage computes in parallel does run on TBB: by default in TBB's shared pool, or,
// with `own_arena`, in an arena whose slots are all reserved for the stage's own threads, so that
// no TBB worker (and no core that tracking uses) is drawn into the stage's work: the densifier's
// background threads, which also lower their priority (`nice`) so that on two cores tracking keeps
// one core and gets the other first whenever it wants it.
#pragma once

#include <ctime>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace qdslam {

struct StageThreadOptions {
  int threads = 1;         // at least 1
  int nice = 0;            // each thread lowers its priority by this many nice levels (0..19)
  bool own_arena = false;  // parallel work in an arena of `threads` slots reserved for them
};

class StageThreads {
 public:
  // Starts the threads; each runs `loop` until it returns. `name` is for log messages.
  StageThreads(std::string name, StageThreadOptions options, std::function<void()> loop);
  // Joins: the owner must first have told `loop` to return (closed its lane, set its stop flag).
  ~StageThreads();
  StageThreads(const StageThreads&) = delete;
  StageThreads& operator=(const StageThreads&) = delete;

  void join();
  int count() const { return static_cast<int>(threads_.size()); }
  // CPU time the threads have used so far (those still running and those that ended), in ms:
  // the stage's share of the process's CPU.
  double cpu_ms() const;

 private:
  struct Arena;
  std::string name_;
  std::unique_ptr<Arena> arena_;
  // Per thread its CPU clock while it runs; an ended thread's total is in ended_cpu_ms_.
  mutable std::mutex cpu_mutex_;
  std::vector<clockid_t> clocks_;
  std::vector<bool> running_;
  double ended_cpu_ms_ = 0;
  std::vector<std::thread> threads_;
};

// Names the calling thread "qd:" + `name`, cut to Linux's 15 characters: what `top -H`, `ps -L`,
// perf and gdb show, so that an OR engineer can see which stage a busy thread belongs to.
void set_thread_name(const std::string& name);

// Lowers the calling thread's priority by `increment` nice levels (clamped to 19). Linux applies
// setpriority with PRIO_PROCESS and a thread id to that thread alone. Raising a priority again
// needs privileges, so this is only done to threads a stage owns. Failure is logged, not fatal.
void lower_thread_priority(int increment, const std::string& who);

}  // namespace qdslam
