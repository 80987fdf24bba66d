// StageThreads (see stage_threads.hpp).
#include "core/base/stage_threads.hpp"

#include <sys/resource.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "core/base/log.hpp"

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
  for (int i = 0; i < n; ++i) {
    threads_.emplace_back([this, options, loop] {
      lower_thread_priority(options.nice, name_);
      if (arena_) {
        arena_->arena.execute([&] { loop(); });
      } else {
        loop();
      }
    });
  }
}

StageThreads::~StageThreads() { join(); }

void StageThreads::join() {
  for (std::thread& t : threads_)
    if (t.joinable()) t.join();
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
