// qdslam::client — a small C++ API for navigation / AR software on top of SlamSubscriber:
// the latest camera pose with its age, the latest clouds (waitable), the server status, and a
// command helper with a three-way outcome. Everything is thread-safe; waits are bounded.
//
//   qdslam::transport::DdsOptions dds;            // domain 0, namespace "qdslam"
//   qdslam::client::NavClient nav(dds);
//   nav.wait_for_server(std::chrono::seconds(5));
//   if (auto p = nav.latest_pose(); p && p->age < std::chrono::milliseconds(100)) use(p->pose);
//   auto cloud = nav.wait_for_dense_cloud(0, std::chrono::seconds(30));  // first dense cloud
//
// See clients/example/nav_example.cpp for a complete program.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "transport/slam_topics.hpp"

namespace qdslam::client {

using Clock = std::chrono::steady_clock;

struct PoseSample {
  StampedPose pose;           // T_w_c and the server's timestamp (seconds)
  Clock::duration age{};      // time since it arrived here (at the latest_pose() / wait call)
  std::uint64_t sequence = 0; // 1 for the first pose received, then +1 per pose
};

struct CloudSample {
  double stamp = 0;
  PointCloud cloud;
  std::uint64_t generation = 0;  // 1 for the first cloud of this topic, then +1 per cloud
  Clock::time_point received{};
};

enum class CommandOutcome { kOk, kError, kTimeout };

struct CommandResult {
  CommandOutcome outcome = CommandOutcome::kTimeout;
  transport::CommandReply reply;  // empty on timeout
  bool ok() const { return outcome == CommandOutcome::kOk; }
};

class NavClient {
 public:
  explicit NavClient(const transport::DdsOptions& options, std::string client_id = {});
  NavClient(const NavClient&) = delete;
  NavClient& operator=(const NavClient&) = delete;

  bool wait_for_server(std::chrono::milliseconds timeout);

  // Latest pose; nullopt before the first one.
  std::optional<PoseSample> latest_pose() const;
  // Waits for a pose with sequence > after (0: any pose); nullopt at the timeout.
  std::optional<PoseSample> wait_for_pose(std::uint64_t after, std::chrono::milliseconds timeout) const;

  // Latest clouds (immutable, shared); null before the first one.
  std::shared_ptr<const CloudSample> latest_dense_cloud() const;
  std::shared_ptr<const CloudSample> latest_sparse_map() const;
  // Waits for a cloud with generation > after (0: any cloud); null at the timeout.
  std::shared_ptr<const CloudSample> wait_for_dense_cloud(std::uint64_t after, std::chrono::milliseconds timeout) const;
  std::shared_ptr<const CloudSample> wait_for_sparse_map(std::uint64_t after, std::chrono::milliseconds timeout) const;

  std::optional<transport::Status> latest_status() const;
  // Keyframe poses of the latest rt/<ns>/keyframes message (empty before the first).
  Trajectory keyframes() const;

  // Sends a command and waits for the reply (see transport::known_commands()).
  CommandResult command(const std::string& command, const std::string& argument = {},
                        std::chrono::milliseconds timeout = std::chrono::seconds(10));

  transport::SlamSubscriber& subscriber() { return *subscriber_; }

 private:
  struct Latest;
  std::shared_ptr<Latest> latest_;  // shared with the DDS callbacks
  std::unique_ptr<transport::SlamSubscriber> subscriber_;
};

}  // namespace qdslam::client
