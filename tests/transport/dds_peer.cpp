// Test helper process for the two-process DDS tests (tests/transport/two_process_test.cpp).
//   qdslam_dds_peer server --domain D [--timeout S]: a scripted SlamPublisher. Prints "ready",
//     waits for a subscriber, publishes a dense cloud, a sparse map, keyframes and a status,
//     then poses every 5 ms until a "finish_exploration" command arrives (replied ok) or S s pass.
//   qdslam_dds_peer subscriber --domain D [--timeout S]: a SlamSubscriber that prints "ready" once
//     matched with a server and "pose <t>" for each pose, until S seconds pass.
// Loopback-only always. Exit 0 on the scripted end, 1 on a timeout or error.
#include <CLI/CLI.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <iostream>
#include <mutex>

#include "transport/slam_topics.hpp"

using namespace std::chrono_literals;
using namespace qdslam;
using namespace qdslam::transport;

namespace {

PointCloud test_cloud(std::size_t n) {
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.points.emplace_back(f, 2.0f * f, -f);
    c.normals.emplace_back(0.0f, 0.0f, 1.0f);
    c.colors.push_back({static_cast<std::uint8_t>(i % 251), 7, 9});
  }
  c.scalars.push_back({"confidence", std::vector<float>(n, 0.5f)});
  return c;
}

int run_server(const DdsOptions& o, int timeout_s) {
  SlamPublisher pub(o);
  std::mutex m;
  std::condition_variable cv;
  bool finished = false;
  pub.on_command([&](const Command& c) {
    if (c.command == "finish_exploration") {
      {
        std::lock_guard lock(m);
        finished = true;
      }
      cv.notify_all();
    }
    return CommandReply{0, "", true, "peer did " + c.command, c.argument};
  });
  std::cout << "ready" << std::endl;
  if (!pub.wait_for_subscribers(1, std::chrono::seconds(timeout_s))) return 1;
  pub.publish_dense_cloud(10.0, test_cloud(50000));
  pub.publish_sparse_map(9.0, test_cloud(1000));
  pub.publish_keyframes(8.0, {{7.0, SE3d::Identity()}, {8.0, SE3d(Eigen::Translation3d(1, 2, 3))}});
  Status st;
  st.tracking_state = "OK";
  st.keyframes = 2;
  pub.publish_status(st);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  std::unique_lock lock(m);
  for (int i = 0; !finished; ++i) {
    lock.unlock();
    SE3d T = SE3d::Identity();
    T.translation() = Eigen::Vector3d(0.001 * i, 0, 0);
    pub.publish_pose({1.0 + 0.005 * i, T});
    lock.lock();
    // The pose rate is paced by waiting on the finish signal, not by sleeping.
    if (cv.wait_for(lock, 5ms, [&] { return finished; })) break;
    if (std::chrono::steady_clock::now() > deadline) return 1;
  }
  lock.unlock();
  pub.wait_for_acknowledgments(2s);  // let the reply reach the client before we leave
  return 0;
}

int run_subscriber(const DdsOptions& o, int timeout_s) {
  SlamSubscriber sub(o);
  std::mutex out;
  sub.on_pose([&](const StampedPose& p) {
    std::lock_guard lock(out);
    std::cout << "pose " << p.timestamp << std::endl;
  });
  if (!sub.wait_for_server(std::chrono::seconds(timeout_s))) return 1;
  {
    std::lock_guard lock(out);
    std::cout << "ready" << std::endl;
  }
  // Runs until the timeout; the test stops (SIGSTOP) and ends (SIGKILL) it as it needs.
  std::mutex m;
  std::condition_variable never;
  std::unique_lock lock(m);
  never.wait_for(lock, std::chrono::seconds(timeout_s), [] { return false; });
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"qdslam DDS test peer (server or subscriber), loopback only"};
  std::string mode;
  int domain = 0, timeout_s = 20;
  app.add_option("mode", mode, "server | subscriber")->required()->check(CLI::IsMember({"server", "subscriber"}));
  app.add_option("--domain", domain, "DDS domain id")->required();
  app.add_option("--timeout", timeout_s, "seconds before giving up");
  CLI11_PARSE(app, argc, argv);
  DdsOptions o;
  o.domain_id = domain;
  o.loopback_only = true;
  try {
    return mode == "server" ? run_server(o, timeout_s) : run_subscriber(o, timeout_s);
  } catch (const std::exception& e) {
    std::cerr << "qdslam_dds_peer: " << e.what() << "\n";
    return 1;
  }
}
