// Queue policies of the server: publishing is latest-wins per topic (a stalled consumer never
// blocks the producer and never builds a backlog; replaced samples are counted), and the camera ->
// tracking queue drops the oldest frame and counts it. Percentiles of the stage statistics.
#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <thread>

#include "core/base/bounded_queue.hpp"
#include "server/pipeline/latest_lane.hpp"
#include "server/pipeline/stage_stats.hpp"

namespace qdslam::server {
namespace {

using namespace std::chrono_literals;

TEST(LatestWinsLane, StalledConsumerNeverBlocksTheProducerAndOnlyTheNewestRuns) {
  LatestWinsLane lane({"cloud", "pose"});
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::promise<void> entered;
  std::atomic<int> ran_first{0};
  lane.post(0, [&] {
    entered.set_value();
    released.wait();  // a subscriber that stalls the publishing thread
    ran_first = 1;
  });
  entered.get_future().wait();
  std::vector<int> ran;
  std::mutex m;
  // The producer keeps posting while the lane is stuck: every post returns at once.
  for (int i = 0; i < 100; ++i) {
    lane.post(0, [&, i] {
      std::lock_guard lock(m);
      ran.push_back(i);
    });
  }
  EXPECT_EQ(lane.pending(), 2u) << "one running + one waiting: no backlog";
  EXPECT_EQ(lane.stats(0).dropped(), 99u) << "replaced samples are counted";
  release.set_value();
  ASSERT_TRUE(lane.drain(10s));
  EXPECT_EQ(ran_first, 1);
  EXPECT_EQ(ran, std::vector<int>{99});
  EXPECT_EQ(lane.stats(0).processed(), 2u);
  EXPECT_EQ(lane.stats(1).processed(), 0u);
}

TEST(LatestWinsLane, TopicsKeepTheirOwnSlotsAndRunOldestFirst) {
  LatestWinsLane lane({"a", "b", "c"});
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::promise<void> entered;
  lane.post(2, [&] {
    entered.set_value();
    released.wait();
  });
  entered.get_future().wait();
  std::vector<std::string> order;
  std::mutex m;
  auto job = [&](std::string name) {
    return [&, name] {
      std::lock_guard lock(m);
      order.push_back(name);
    };
  };
  lane.post(1, job("b1"));
  lane.post(0, job("a1"));
  lane.post(1, job("b2"));  // replaces b1, and is now the newest post
  release.set_value();
  ASSERT_TRUE(lane.drain(10s));
  EXPECT_EQ(order, (std::vector<std::string>{"a1", "b2"}));
  EXPECT_EQ(lane.stats(1).dropped(), 1u);
  EXPECT_EQ(lane.stats(0).dropped(), 0u);
}

TEST(LatestWinsLane, AThrowingJobIsCountedAndTheLaneGoesOn) {
  LatestWinsLane lane({"x"});
  lane.post(0, [] { throw std::runtime_error("serialisation failed"); });
  ASSERT_TRUE(lane.drain(10s));
  std::atomic<bool> ran{false};
  lane.post(0, [&] { ran = true; });
  ASSERT_TRUE(lane.drain(10s));
  EXPECT_TRUE(ran);
  EXPECT_EQ(lane.stats(0).dropped(), 1u);
  EXPECT_EQ(lane.stats(0).processed(), 1u);
}

TEST(LatestWinsLane, DestructorRunsWhatIsPending) {
  std::atomic<int> ran{0};
  {
    LatestWinsLane lane({"x", "y"});
    lane.post(0, [&] { ++ran; });
    lane.post(1, [&] { ++ran; });
  }
  EXPECT_EQ(ran, 2);
}

TEST(CaptureQueuePolicy, DropOldestKeepsTheNewestFramesAndCountsEveryDrop) {
  BoundedQueue<int> q(3);
  for (int i = 0; i < 10; ++i) EXPECT_TRUE(q.push_drop_oldest(i));  // never waits
  EXPECT_EQ(q.dropped(), 7u);
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(q.pop(), 7);
  EXPECT_EQ(q.pop(), 8);
  EXPECT_EQ(q.pop(), 9);
  q.close();
  EXPECT_FALSE(q.push_drop_oldest(10));
  EXPECT_EQ(q.pop(), std::nullopt);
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
}  // namespace qdslam::server
