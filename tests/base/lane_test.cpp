// Lane: each policy when full, urgent pushes, close semantics, and a producer/consumer stress run
// (run under TSan).
#include "core/base/lane.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

namespace qdslam {
namespace {

TEST(Lane, BlockingWaitsForRoomAndLosesNothing) {
  Lane<int> q(LanePolicy::kBlocking, 2);
  EXPECT_TRUE(q.push(1));
  EXPECT_TRUE(q.push(2));
  EXPECT_TRUE(q.full());
  std::atomic<bool> pushed{false};
  std::thread producer([&] {
    q.push(3);  // waits: the lane is full
    pushed = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_FALSE(pushed.load());
  EXPECT_EQ(*q.pop(), 1);
  producer.join();
  EXPECT_TRUE(pushed.load());
  EXPECT_EQ(*q.pop(), 2);
  EXPECT_EQ(*q.pop(), 3);
  EXPECT_EQ(q.dropped(), 0u);
}

TEST(Lane, DropOldestKeepsTheNewestAndCounts) {
  Lane<int> q(LanePolicy::kDropOldest, 3);
  for (int i = 0; i < 10; ++i) EXPECT_TRUE(q.push(i));  // never waits
  EXPECT_EQ(q.dropped(), 7u);
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(*q.pop(), 7);
  EXPECT_EQ(*q.pop(), 8);
  EXPECT_EQ(*q.pop(), 9);
}

TEST(Lane, LatestWinsHoldsOneWhateverTheCapacity) {
  Lane<int> q(LanePolicy::kLatestWins, 8);
  EXPECT_EQ(q.capacity(), 1u);
  for (int i = 0; i < 5; ++i) q.push(i);
  EXPECT_EQ(q.dropped(), 4u);
  EXPECT_EQ(*q.try_pop(), 4);
  EXPECT_FALSE(q.try_pop().has_value());
}

TEST(Lane, UrgentPushesNeverWaitNorDrop) {
  for (LanePolicy p : {LanePolicy::kBlocking, LanePolicy::kDropOldest, LanePolicy::kLatestWins}) {
    Lane<int> q(p, 1);
    EXPECT_TRUE(q.push(1));
    EXPECT_TRUE(q.push_urgent(2));  // beyond the capacity; the full blocking lane does not wait
    EXPECT_EQ(q.size(), 2u) << to_string(p);
    EXPECT_EQ(q.dropped(), 0u) << to_string(p);
    EXPECT_EQ(*q.pop(), 1);
    EXPECT_EQ(*q.pop(), 2);
  }
}

TEST(Lane, CloseDrainsThenEnds) {
  Lane<int> q(LanePolicy::kDropOldest, 4);
  q.push(1);
  q.close();
  EXPECT_FALSE(q.push(2));
  EXPECT_FALSE(q.push_urgent(3));
  EXPECT_EQ(*q.pop(), 1);
  EXPECT_FALSE(q.pop().has_value());
  EXPECT_EQ(q.dropped(), 0u);  // refused after close is not a policy drop
}

TEST(Lane, CloseWakesABlockedConsumerAndABlockedProducer) {
  Lane<int> q(LanePolicy::kBlocking, 1);
  std::optional<int> got = 5;
  std::thread consumer([&] { got = q.pop(); });
  q.close();
  consumer.join();
  EXPECT_FALSE(got.has_value());

  Lane<int> full(LanePolicy::kBlocking, 1);
  full.push(1);
  std::atomic<int> result{-1};
  std::thread producer([&] { result = full.push(2) ? 1 : 0; });
  full.close();
  producer.join();
  EXPECT_EQ(result.load(), 0);
}

TEST(Lane, PopUntilEndsAtTheDeadlineOnAValueOrOnWake) {
  using clock = std::chrono::steady_clock;
  Lane<int> q(LanePolicy::kDropOldest, 2);
  EXPECT_FALSE(q.pop_until(clock::now() + std::chrono::milliseconds(20)).has_value());  // deadline
  q.push(1);
  EXPECT_EQ(q.pop_until(clock::now() + std::chrono::seconds(10)), 1);
  // A wake before the wait is kept: the next pop_until returns at once, empty-handed.
  q.wake();
  const auto t0 = clock::now();
  EXPECT_FALSE(q.pop_until(t0 + std::chrono::seconds(10)).has_value());
  EXPECT_LT(clock::now() - t0, std::chrono::seconds(5));
  // A wake during the wait ends it.
  std::thread waker([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    q.wake();
  });
  EXPECT_FALSE(q.pop_until(clock::now() + std::chrono::seconds(10)).has_value());
  waker.join();
  // Values go first: a wake with a value waiting returns the value, then the wake.
  q.push(2);
  q.wake();
  EXPECT_EQ(q.pop_until(clock::now() + std::chrono::seconds(10)), 2);
  EXPECT_FALSE(q.pop_until(clock::now() + std::chrono::seconds(10)).has_value());
  q.push(3);
  q.clear();
  EXPECT_EQ(q.size(), 0u);
  EXPECT_EQ(q.dropped(), 0u);
  EXPECT_TRUE(q.push(4)) << "clear() leaves the lane open";
}

TEST(Lane, ProducersAndConsumersLoseNothing) {
  Lane<int> q(LanePolicy::kBlocking, 8);
  constexpr int kPerProducer = 20000;
  std::vector<std::thread> producers;
  for (int p = 0; p < 3; ++p) {
    producers.emplace_back([&, p] {
      for (int i = 0; i < kPerProducer; ++i) q.push(p * kPerProducer + i);
    });
  }
  std::atomic<long long> sum{0};
  std::atomic<int> count{0};
  std::vector<std::thread> consumers;
  for (int c = 0; c < 2; ++c) {
    consumers.emplace_back([&] {
      while (auto v = q.pop()) {
        sum += *v;
        ++count;
      }
    });
  }
  for (auto& t : producers) t.join();
  q.close();
  for (auto& t : consumers) t.join();
  const long long n = 3LL * kPerProducer;
  EXPECT_EQ(count.load(), n);
  EXPECT_EQ(sum.load(), n * (n - 1) / 2);
}

}  // namespace
}  // namespace qdslam
