// Stage: both run modes, each lane policy under a stalled body, flush, stop, failures, statistics;
// StageThreads: own arena, priority and thread names; percentiles of StageStats (run under TSan).
#include "core/base/stage.hpp"

#include <gtest/gtest.h>
#include <pthread.h>
#include <sys/resource.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <future>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

namespace qdslam {
namespace {

using namespace std::chrono_literals;

// A body that blocks until released: a stalled consumer downstream.
struct Gate {
  std::mutex m;
  std::condition_variable cv;
  bool open = false;
  std::atomic<int> entered{0};
  void wait() {
    ++entered;
    std::unique_lock lock(m);
    cv.wait(lock, [&] { return open; });
  }
  void release() {
    std::lock_guard lock(m);
    open = true;
    cv.notify_all();
  }
};

void wait_until(const std::function<bool()>& done) {
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (!done() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(1ms);
  ASSERT_TRUE(done());
}

// A threaded stage whose body stalls on the value 0 until the gate opens (a stalled consumer
// downstream), recording the values it handled in order; constructed with the 0 already stalled.
struct StalledStage {
  Gate gate;
  std::vector<int> seen;
  Stage<int> stage;
  StalledStage(LanePolicy policy, std::size_t capacity)
      : stage({"stalled", policy, capacity, RunMode::kThreaded}, [this](int& v) {
          if (v == 0) gate.wait();
          seen.push_back(v);
        }) {
    stage.post(0);
    wait_until([&] { return gate.entered.load() == 1; });
  }
};

TEST(Stage, SequentialRunsTheBodyOnTheCallersThreadInOrder) {
  std::vector<int> seen;
  std::thread::id where;
  Stage<int> s({"seq", LanePolicy::kBlocking, 1, RunMode::kSequential}, [&](int& v) {
    seen.push_back(v);
    where = std::this_thread::get_id();
  });
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(s.post(i));
  EXPECT_EQ(seen, (std::vector<int>{0, 1, 2, 3, 4}));  // handled before post() returned
  EXPECT_EQ(where, std::this_thread::get_id());
  EXPECT_EQ(s.stats().processed(), 5u);
  EXPECT_EQ(s.stats().latency().samples, 5u);
  EXPECT_TRUE(s.flush(0ms));
  s.stop();
  EXPECT_FALSE(s.post(9));
  EXPECT_EQ(seen.size(), 5u);
}

TEST(Stage, SequentialFailurePropagatesAndIsCounted) {
  Stage<int> s({"seq", LanePolicy::kBlocking, 1, RunMode::kSequential}, [](int& v) {
    if (v < 0) throw std::runtime_error("negative");
  });
  EXPECT_THROW(s.post(-1), std::runtime_error);
  EXPECT_TRUE(s.post(1));
  EXPECT_EQ(s.stats().dropped(), 1u);
  EXPECT_EQ(s.stats().processed(), 1u);
}

TEST(Stage, ThreadedBlockingLosesNothingAndKeepsOrder) {
  std::vector<int> seen;
  std::thread::id where;
  Stage<int> s({"mapping", LanePolicy::kBlocking, 2, RunMode::kThreaded}, [&](int& v) {
    seen.push_back(v);
    where = std::this_thread::get_id();
  });
  for (int i = 0; i < 1000; ++i) EXPECT_TRUE(s.post(i));
  s.flush();
  ASSERT_EQ(seen.size(), 1000u);
  for (int i = 0; i < 1000; ++i) EXPECT_EQ(seen[static_cast<std::size_t>(i)], i);
  EXPECT_NE(where, std::this_thread::get_id());
  EXPECT_EQ(s.stats().processed(), 1000u);
  EXPECT_EQ(s.stats().dropped(), 0u);
  EXPECT_EQ(s.in_flight(), 0u);
}

TEST(Stage, StalledBodyNeverBlocksALatestWinsProducerAndOnlyTheNewestRuns) {
  StalledStage st(LanePolicy::kLatestWins, 1);
  Stage<int>& s = st.stage;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 1; i <= 100; ++i) EXPECT_TRUE(s.post(i));  // the body is stalled: never waits
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  EXPECT_EQ(s.waiting(), 1u);
  EXPECT_EQ(s.in_flight(), 2u);  // the stalled one and the newest
  EXPECT_FALSE(s.flush(20ms));   // still stalled
  st.gate.release();
  EXPECT_TRUE(s.flush(10s));
  EXPECT_EQ(st.seen, (std::vector<int>{0, 100}));
  EXPECT_EQ(s.stats().dropped(), 99u);
  EXPECT_EQ(s.stats().processed(), 2u);
}

TEST(Stage, DropOldestKeepsABurstOfItsDepthInOrder) {
  StalledStage st(LanePolicy::kDropOldest, 3);
  Stage<int>& s = st.stage;
  for (int i = 1; i <= 10; ++i) s.post(i);
  st.gate.release();
  s.flush();
  EXPECT_EQ(st.seen, (std::vector<int>{0, 8, 9, 10}));
  EXPECT_EQ(s.stats().dropped(), 7u);
}

TEST(Stage, UrgentValuesGetPastAFullBlockingLane) {
  StalledStage st(LanePolicy::kBlocking, 1);
  Stage<int>& s = st.stage;
  s.post(1);  // fills the lane
  EXPECT_TRUE(s.full());
  EXPECT_TRUE(s.post_urgent(2));  // would otherwise wait for the stalled body
  st.gate.release();
  s.flush();
  EXPECT_EQ(st.seen, (std::vector<int>{0, 1, 2}));
}

TEST(Stage, AThrowingBodyIsLoggedCountedAndTheStageGoesOn) {
  std::atomic<int> ran{0};
  Stage<int> s({"x", LanePolicy::kBlocking, 4, RunMode::kThreaded}, [&](int& v) {
    if (v == 1) throw std::runtime_error("boom");
    ++ran;
  });
  s.post(1);
  s.post(2);
  s.flush();
  EXPECT_EQ(ran.load(), 1);
  EXPECT_EQ(s.stats().dropped(), 1u);
  EXPECT_EQ(s.stats().processed(), 1u);
}

TEST(Stage, StopHandlesWhatIsWaitingThenRefuses) {
  std::atomic<int> ran{0};
  {
    Gate gate;
    Stage<int> s({"x", LanePolicy::kBlocking, 8, RunMode::kThreaded}, [&](int& v) {
      if (v == 0) gate.wait();
      ++ran;
    });
    s.post(0);
    wait_until([&] { return gate.entered.load() == 1; });
    for (int i = 1; i <= 5; ++i) s.post(i);
    std::thread releaser([&] {
      std::this_thread::sleep_for(20ms);
      gate.release();
    });
    s.stop();
    releaser.join();
    EXPECT_EQ(ran.load(), 6);
    EXPECT_FALSE(s.post(7));
    EXPECT_TRUE(s.flush(0ms));  // nothing left: a flush after stop never waits
  }
  EXPECT_EQ(ran.load(), 6);
}

TEST(Stage, CancelDiscardsWhatIsWaitingAndLetsTheRunningOneFinish) {
  StalledStage st(LanePolicy::kBlocking, 8);
  Stage<int>& s = st.stage;
  for (int i = 1; i <= 5; ++i) s.post(i);
  std::thread releaser([&] {
    std::this_thread::sleep_for(20ms);
    st.gate.release();
  });
  s.cancel();
  releaser.join();
  EXPECT_EQ(st.seen, (std::vector<int>{0}));
  EXPECT_EQ(s.stats().dropped(), 5u);
  EXPECT_EQ(s.in_flight(), 0u);
  EXPECT_TRUE(s.flush(0ms));
  EXPECT_FALSE(s.post(6));
}

TEST(Stage, FlushFromSeveralThreadsWhileProducing) {
  std::atomic<int> ran{0};
  Stage<int> s({"x", LanePolicy::kDropOldest, 4, RunMode::kThreaded}, [&](int&) { ++ran; });
  std::vector<std::thread> producers;
  for (int p = 0; p < 3; ++p)
    producers.emplace_back([&] {
      for (int i = 0; i < 2000; ++i) {
        s.post(i);
        if (i % 200 == 0) {
          EXPECT_TRUE(s.flush(10s));
        }
      }
    });
  for (auto& t : producers) t.join();
  EXPECT_TRUE(s.flush(10s));
  EXPECT_EQ(static_cast<std::uint64_t>(ran.load()) + s.stats().dropped(), 6000u);
}

TEST(StageThreads, OwnArenaHasOnlyTheStagesThreadsAndNiceIsApplied) {
  std::atomic<int> concurrency{0}, nice_seen{-100}, threads_in_loop{0};
  std::mutex m;
  std::set<std::thread::id> workers;
  {
    StageThreads t("bg", StageThreadOptions{2, 5, true}, [&] {
      concurrency = tbb::this_task_arena::max_concurrency();
      nice_seen = getpriority(PRIO_PROCESS, static_cast<id_t>(gettid()));
      ++threads_in_loop;
      // Parallel work inside runs on the arena's reserved slots: only the two stage threads.
      tbb::parallel_for(0, 2000, [&](int) {
        std::lock_guard lock(m);
        workers.insert(std::this_thread::get_id());
      });
    });
    EXPECT_EQ(t.count(), 2);
  }
  EXPECT_EQ(threads_in_loop.load(), 2);
  EXPECT_EQ(concurrency.load(), 2);
  EXPECT_EQ(nice_seen.load(), std::min(19, getpriority(PRIO_PROCESS, 0) + 5));
  EXPECT_LE(workers.size(), 2u);
}

// Each thread carries its stage's name (what top -H and perf show), cut to the kernel's 15 bytes.
TEST(StageThreads, ThreadsAreNamedAfterTheirStage) {
  std::mutex m;
  std::set<std::string> names;
  const auto record = [&] {
    char buf[32] = {};
    ASSERT_EQ(pthread_getname_np(pthread_self(), buf, sizeof buf), 0);
    std::lock_guard lock(m);
    names.insert(buf);
  };
  { StageThreads t("mapping", StageThreadOptions{2, 0, false}, record); }
  { StageThreads t("a_very_long_stage_name", StageThreadOptions{}, record); }
  EXPECT_EQ(names, (std::set<std::string>{"qd:mapping", "qd:a_very_long_"}));
}

// A stage's CPU: its threads' own, while they run and after they end; a sequential stage has none
// of its own (its body runs on the caller's thread).
TEST(StageThreads, CpuTimeCountsRunningAndEndedThreads) {
  std::atomic<bool> stop{false};
  const auto burn = [](double ms) {
    const double until = thread_cpu_ms() + ms;
    volatile double x = 0;
    while (thread_cpu_ms() < until) x = x + 1.0;
  };
  {
    StageThreads t("cpu", StageThreadOptions{2, 0, false}, [&] {
      burn(60);
      while (!stop) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    });
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (t.cpu_ms() < 120 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    EXPECT_GE(t.cpu_ms(), 120.0) << "both running threads' CPU";
    stop = true;
    t.join();
    const double ended = t.cpu_ms();
    EXPECT_GE(ended, 120.0) << "kept after the threads ended";
    EXPECT_EQ(t.cpu_ms(), ended);
  }
  Stage<int> seq(StageOptions{"seq", LanePolicy::kBlocking, 1, RunMode::kSequential}, [&](int&) { burn(5); });
  seq.post(1);
  EXPECT_EQ(seq.cpu_ms(), 0.0);
  Stage<int> threaded(StageOptions{"thr", LanePolicy::kBlocking, 1, RunMode::kThreaded}, [&](int&) { burn(20); });
  threaded.post(1);
  threaded.flush();
  EXPECT_GE(threaded.cpu_ms(), 20.0);
}

TEST(StageStats, PercentilesOverTheWindow) {
  StageStats s("t", 100);
  EXPECT_EQ(s.latency().samples, 0u);
  EXPECT_EQ(s.latency().p50_ms, 0.0);
  for (int i = 1; i <= 100; ++i) s.add_latency(i);
  LatencySummary l = s.latency();
  EXPECT_EQ(l.samples, 100u);
  EXPECT_EQ(l.p50_ms, 50.0);
  EXPECT_EQ(l.p99_ms, 99.0);
  // The window slides: 100 new samples of 1000 ms replace the old ones.
  for (int i = 0; i < 100; ++i) s.add_latency(1000);
  l = s.latency();
  EXPECT_EQ(l.p50_ms, 1000.0);
  s.add_processed(3);
  s.add_dropped();
  EXPECT_EQ(s.processed(), 3u);
  EXPECT_EQ(s.dropped(), 1u);
  std::vector<double> v{5, 1, 4, 2, 3};
  EXPECT_EQ(percentile(v, 0.0), 1.0);
  EXPECT_EQ(percentile(v, 1.0), 5.0);
  EXPECT_EQ(percentile(v, 0.5), 3.0);
}

}  // namespace
}  // namespace qdslam
