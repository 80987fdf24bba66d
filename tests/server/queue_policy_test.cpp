// The server's capture -> tracking lane: a camera, or a recording paced like one, drops the
// oldest frame when tracking falls behind and counts it; a recording read with `pace: fast` waits
// and loses nothing. (The lane policies themselves: tests/base/lane_test.cpp and stage_test.cpp.)
#include <gtest/gtest.h>

#include "core/base/lane.hpp"
#include "server/pipeline/server_pipeline.hpp"

namespace qdslam::server {
namespace {

SourceConfig source(const std::string& kind, const std::string& pace) {
  SourceConfig s;
  s.kind = kind;
  s.pace = pace;
  return s;
}

TEST(CaptureQueuePolicy, LiveSourcesDropTheOldestAndFastReplaysWait) {
  EXPECT_EQ(capture_policy(source("v4l2", "realtime")), LanePolicy::kDropOldest);
  EXPECT_EQ(capture_policy(source("libcamera", "fast")), LanePolicy::kDropOldest);  // a camera cannot wait
  EXPECT_EQ(capture_policy(source("dataset", "realtime")), LanePolicy::kDropOldest);
  EXPECT_EQ(capture_policy(source("dataset", "fast")), LanePolicy::kBlocking);
  EXPECT_EQ(capture_policy(source("video", "fast")), LanePolicy::kBlocking);
}

TEST(CaptureQueuePolicy, DropOldestKeepsTheNewestFramesAndCountsEveryDrop) {
  Lane<int> q(capture_policy(source("v4l2", "realtime")), 3);
  for (int i = 0; i < 10; ++i) EXPECT_TRUE(q.push(i));  // never waits
  EXPECT_EQ(q.dropped(), 7u);
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(q.pop(), 7);
  EXPECT_EQ(q.pop(), 8);
  EXPECT_EQ(q.pop(), 9);
  q.close();
  EXPECT_FALSE(q.push(10));
  EXPECT_EQ(q.pop(), std::nullopt);
}

}  // namespace
}  // namespace qdslam::server
