// StageThreads (see stage_threads.hpp).
#include "core/base/stage_threads.hpp"

#include <pthread.h>
#include <sys/resource.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"

namespace qdslam {

struct StageThreads::Arena {
  tbb::task_arena arena;
  explicit Arena(int slots) : arena(slots, static_cast<unsigned>(slots)) {}  // all slots reserved
};

StageThreads::StageThreads(std::string name, StageThreadOptions options, std::function<void()> loop)
    : name_(std::move(name)) {
  const int n = std::max(1, options.threads);
  if (options.own_arena) arena_ = std::make_unique<Arena>(n);
  threads_.reserve(static_cast<std::size_t>(n));
  clocks_.assign(static_cast<std::size_t>(n), clockid_t{});
  running_.assign(static_cast<std::size_t>(n), false);
  for (int i = 0; i < n; ++i) {
    threads_.emplace_back([this, options, loop, i] {
      {
        std::lock_guard lock(cpu_mutex_);
        running_[static_cast<std::size_t>(i)] =
            pthread_getcpuclockid(pthread_self(), &clocks_[static_cast<std::size_t>(i)]) == 0;
      }
      set_thread_name(name_);
      lower_thread_priority(options.nice, name_);
      if (arena_) {
        arena_->arena.execute([&] { loop(); });
      } else {
        loop();
      }
      std::lock_guard lock(cpu_mutex_);
      ended_cpu_ms_ += thread_cpu_ms();
      running_[static_cast<std::size_t>(i)] = false;
    });
  }
}

StageThreads::~StageThreads() { join(); }

double StageThreads::cpu_ms() const {
  std::lock_guard lock(cpu_mutex_);
  double ms = ended_cpu_ms_;
  for (std::size_t i = 0; i < clocks_.size(); ++i)
    if (running_[i]) ms += clock_ms(clocks_[i]);
  return ms;
}

void StageThreads::join() {
  for (std::thread& t : threads_)
    if (t.joinable()) t.join();
}

void set_thread_name(const std::string& name) {
  const std::string n = ("qd:" + name).substr(0, 15);  // the kernel's limit without the terminator
  pthread_setname_np(pthread_self(), n.c_str());       // fails only on a name too long: cut above
}

void lower_thread_priority(int increment, const std::string& who) {
  if (increment <= 0) return;
  const auto tid = static_cast<id_t>(gettid());
  errno = 0;
  const int now = getpriority(PRIO_PROCESS, tid);
  if (errno != 0 || setpriority(PRIO_PROCESS, tid, std::min(19, now + increment)) != 0)
    log().warn("{}: cannot lower the thread's priority (nice +{}): {}", who, increment, std::strerror(errno));
}

}  // namespace qdslam
