// SlamPublisher: the server's DDS topics. Every publish_* posts to the topic's own Stage
// (core/base/stage.hpp: a thread per topic behind a latest-wins or drop-oldest lane), so a writer
// stalled by a slow reader holds up only that topic's thread, never the caller (tracking) or
// another topic; publish_* is a move under a mutex. Commands run on one command thread so a long
// command (save_map) never blocks DDS reception.
#include <algorithm>
#include <cmath>
#include <deque>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <map>
#include <set>
#include <thread>

#include "core/base/log.hpp"
#include "core/base/stage.hpp"
#include "geometry_msgs/msg/PoseStampedPubSubTypes.h"
#include "nav_msgs/msg/PathPubSubTypes.h"
#include "qdslam_msgs/msg/CommandPubSubTypes.h"
#include "qdslam_msgs/msg/CommandReplyPubSubTypes.h"
#include "qdslam_msgs/msg/StatusPubSubTypes.h"
#include "tf2_msgs/msg/TFMessagePubSubTypes.h"
#include "transport/cloud_type.hpp"
#include "transport/dds_entities.hpp"
#include "transport/slam_topics.hpp"
#include "transport/wire.hpp"

namespace qdslam::transport {

using detail::ReturnCode;
using detail::TopicKind;
namespace dds = eprosima::fastdds::dds;

const std::vector<std::string>& known_commands() {
  static const std::vector<std::string> kCommands = {
      "reset", "finish_exploration", "start_densification", "stop_densification", "save_map",
      "save_cloud", "set_matcher", "set_denoiser", "get_config"};
  return kCommands;
}

namespace {

// Commands waiting for the command thread; beyond this a client gets a "busy" reply at once.
constexpr std::size_t kCommandQueueCapacity = 64;
// Poses waiting for the pose thread (~2 s at 30 fps), beyond which the oldest goes: a burst while
// that thread waits for a CPU is written in order, not thinned; tracking still never waits. For
// clouds, the keyframe path and the status only the newest matters (latest-wins).
constexpr std::size_t kPoseQueueDepth = 64;
// Replies remembered per (client, request) so a resent request is answered, not executed twice.
constexpr std::size_t kReplyCacheSize = 256;

struct Keyframes {
  double stamp = 0;
  Trajectory poses;
};
struct StampedCloud {
  double stamp = 0;
  std::shared_ptr<const PointCloud> cloud;
};

// The lane of one topic: its writer runs on the stage's thread.
template <class T>
std::unique_ptr<Stage<T>> topic_stage(const std::string& topic, typename Stage<T>::Body write, std::size_t depth = 1) {
  const LanePolicy policy = depth > 1 ? LanePolicy::kDropOldest : LanePolicy::kLatestWins;
  return std::make_unique<Stage<T>>(StageOptions{"dds " + topic, policy, depth, RunMode::kThreaded}, std::move(write));
}

void write_or_throw(dds::DataWriter* writer, void* sample) {
  if (!writer->write(sample))
    throw Error("write on " + writer->get_topic()->get_name() + " was refused (history full or no resources)");
}

// Stamps are checked in the caller's thread, so a bad one is the caller's InputError, not a
// warning from a publisher thread.
void check_stamp(double stamp, const char* what) {
  if (!std::isfinite(stamp) || stamp < 0.0)
    throw InputError(std::string(what) + ": timestamp " + std::to_string(stamp) + " s (allowed: finite, >= 0)");
}

std::string validate(const Command& c) {
  if (c.command.empty()) return "empty command";
  const auto& known = known_commands();
  if (std::find(known.begin(), known.end(), c.command) == known.end()) {
    std::string list;
    for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
    return "unknown command '" + c.command + "' (known: " + list + ")";
  }
  return {};
}

}  // namespace

struct SlamPublisher::Impl : public dds::DataReaderListener {
  explicit Impl(const DdsOptions& o) : options(o) {
    participant = detail::create_participant(options, "qdslam-server", detail::kPublisherShmSegmentBytes);
    try {
      build();
    } catch (...) {
      detail::destroy_participant(participant);
      throw;
    }
  }

  ~Impl() override {
    // Workers first (they use the writers), then the command thread, then DDS.
    pose_lane.reset();
    keyframes_lane.reset();
    sparse_lane.reset();
    dense_lane.reset();
    status_lane.reset();
    // Commands still waiting are not run at shutdown; the one running finishes.
    if (commands) commands->cancel();
    detail::destroy_participant(participant);
  }

  void build() {
    using namespace geometry_msgs::msg::dds_;
    const auto pose_type = detail::register_type<PoseStamped_PubSubType>(*participant);
    const auto tf_type = detail::register_type<tf2_msgs::msg::dds_::TFMessage_PubSubType>(*participant);
    const auto path_type = detail::register_type<nav_msgs::msg::dds_::Path_PubSubType>(*participant);
    const auto cloud_type = detail::register_type<detail::CloudPubSubType>(*participant);
    const auto status_type = detail::register_type<qdslam_msgs::msg::dds_::Status_PubSubType>(*participant);
    const auto command_type = detail::register_type<qdslam_msgs::msg::dds_::Command_PubSubType>(*participant);
    const auto reply_type = detail::register_type<qdslam_msgs::msg::dds_::CommandReply_PubSubType>(*participant);

    publisher = participant->create_publisher(dds::PUBLISHER_QOS_DEFAULT);
    subscriber = participant->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
    if (publisher == nullptr || subscriber == nullptr) throw Error("Fast DDS could not create publisher/subscriber");

    auto topic = [&](const std::string& leaf, const std::string& type) {
      return detail::make_topic(*participant, detail::topic_name(options, leaf), type);
    };
    pose_writer = detail::make_writer(*publisher, topic("camera_pose", pose_type), TopicKind::kPose, &pose_matches);
    tf_writer = detail::make_writer(*publisher, detail::make_topic(*participant, detail::global_topic_name("tf"), tf_type),
                                    TopicKind::kTf, nullptr);
    const bool limited = options.cloud_rate_limit_mbps > 0.0;
    keyframes_writer = detail::make_writer(*publisher, topic("keyframes", path_type), TopicKind::kKeyframes, nullptr, limited);
    sparse_writer = detail::make_writer(*publisher, topic("sparse_map", cloud_type), TopicKind::kCloud, &sparse_matches, limited);
    dense_writer = detail::make_writer(*publisher, topic("dense_cloud", cloud_type), TopicKind::kCloud, &dense_matches, limited);
    status_writer = detail::make_writer(*publisher, topic("status", status_type), TopicKind::kStatus, nullptr);
    reply_writer = detail::make_writer(*publisher, topic("command_reply", reply_type), TopicKind::kCommandReply, nullptr);
    command_reader = detail::make_reader(*subscriber, topic("command", command_type), TopicKind::kCommand, this);

    const std::string world = options.world_frame, camera = options.camera_frame;
    pose_lane = topic_stage<StampedPose>(
        "camera_pose",
        [this, world, camera](StampedPose& p) {
          auto pose = wire::to_pose_stamped(p, world);
          write_or_throw(pose_writer, &pose);
          auto tf = wire::to_tf(p, world, camera);
          write_or_throw(tf_writer, &tf);
        },
        kPoseQueueDepth);
    keyframes_lane = topic_stage<Keyframes>("keyframes", [this, world](Keyframes& k) {
      auto path = wire::to_path(k.stamp, k.poses, world);
      write_or_throw(keyframes_writer, &path);
    });
    // Clouds are packed straight into the CDR payload by CloudPubSubType.
    sparse_lane = topic_stage<StampedCloud>("sparse_map", [this, world](StampedCloud& c) {
      detail::CloudWireSample sample{c.stamp, world, std::move(c.cloud), {}};
      write_or_throw(sparse_writer, &sample);
    });
    dense_lane = topic_stage<StampedCloud>("dense_cloud", [this, world](StampedCloud& c) {
      detail::CloudWireSample sample{c.stamp, world, std::move(c.cloud), {}};
      write_or_throw(dense_writer, &sample);
    });
    status_lane = topic_stage<Status>("status", [this](Status& s) {
      auto msg = wire::to_status(s);
      write_or_throw(status_writer, &msg);
    });
    commands = std::make_unique<Stage<Command>>(
        StageOptions{"commands", LanePolicy::kBlocking, kCommandQueueCapacity, RunMode::kThreaded},
        [this](Command& c) { run_command(c); });
  }

  // DDS thread: queue the command, answer at once only when it cannot be queued.
  void on_data_available(dds::DataReader* reader) override {
    wire::CommandMsg msg;
    dds::SampleInfo info;
    while (reader->take_next_sample(&msg, &info) == ReturnCode::RETCODE_OK) {
      if (!info.valid_data) continue;
      Command c = wire::from_command(msg);
      std::unique_lock lock(command_mutex);
      const auto key = std::make_pair(c.client_id, c.request_id);
      if (in_progress.count(key) != 0) continue;  // a resend of a command still queued or running
      if (const auto it = reply_cache.find(key); it != reply_cache.end()) {
        const CommandReply cached = it->second;
        lock.unlock();
        send_reply(cached);
        continue;
      }
      // Only this thread posts, so a lane below capacity takes the command without waiting.
      if (commands->in_flight() >= kCommandQueueCapacity) {
        lock.unlock();
        send_reply({c.request_id, c.client_id, false, "server busy: " + std::to_string(kCommandQueueCapacity) +
                                                          " commands already waiting", ""});
        continue;
      }
      in_progress.insert(key);
      lock.unlock();
      commands->post(std::move(c));
    }
  }

  // On the command stage's thread.
  void run_command(const Command& c) {
    std::function<CommandReply(const Command&)> handler;
    {
      std::lock_guard lock(command_mutex);
      handler = command_handler;
    }
    const CommandReply reply = execute(c, handler);
    send_reply(reply);
    std::lock_guard lock(command_mutex);
    const auto key = std::make_pair(c.client_id, c.request_id);
    in_progress.erase(key);
    reply_cache[key] = reply;
    reply_order.push_back(key);
    if (reply_order.size() > kReplyCacheSize) {
      reply_cache.erase(reply_order.front());
      reply_order.pop_front();
    }
  }

  static CommandReply execute(const Command& c, const std::function<CommandReply(const Command&)>& handler) {
    CommandReply reply;
    if (const std::string problem = validate(c); !problem.empty()) {
      reply.ok = false;
      reply.message = problem;
    } else if (!handler) {
      reply.ok = false;
      reply.message = "no command handler installed on this server";
    } else {
      try {
        reply = handler(c);
      } catch (const std::exception& e) {
        reply.ok = false;
        reply.message = std::string("command '") + c.command + "' failed: " + e.what();
        reply.payload.clear();
      } catch (...) {
        reply.ok = false;
        reply.message = "command '" + c.command + "' failed with an unknown exception";
        reply.payload.clear();
      }
    }
    reply.request_id = c.request_id;
    reply.client_id = c.client_id;
    return reply;
  }

  void send_reply(const CommandReply& reply) {
    auto msg = wire::to_reply(reply);
    std::lock_guard lock(reply_mutex);
    if (!reply_writer->write(&msg))
      qdslam::log().warn("dds: reply to request {} of '{}' could not be written", reply.request_id, reply.client_id);
  }

  bool wait_for_acks(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    auto left = [&] { return std::chrono::duration_cast<std::chrono::nanoseconds>(deadline - std::chrono::steady_clock::now()); };
    if (!pose_lane->flush(left()) || !keyframes_lane->flush(left()) || !sparse_lane->flush(left()) ||
        !dense_lane->flush(left()) || !status_lane->flush(left()))
      return false;
    for (auto* w : {pose_writer, tf_writer, keyframes_writer, sparse_writer, dense_writer, status_writer}) {
      const auto remaining = left();
      if (remaining.count() <= 0) return false;
      const eprosima::fastrtps::Duration_t d(static_cast<std::int32_t>(remaining.count() / 1'000'000'000),
                                             static_cast<std::uint32_t>(remaining.count() % 1'000'000'000));
      if (w->wait_for_acknowledgments(d) != ReturnCode::RETCODE_OK) return false;
    }
    return true;
  }

  DdsOptions options;
  dds::DomainParticipant* participant = nullptr;
  dds::Publisher* publisher = nullptr;
  dds::Subscriber* subscriber = nullptr;
  dds::DataWriter *pose_writer = nullptr, *tf_writer = nullptr, *keyframes_writer = nullptr,
                  *sparse_writer = nullptr, *dense_writer = nullptr, *status_writer = nullptr,
                  *reply_writer = nullptr;
  dds::DataReader* command_reader = nullptr;
  detail::MatchSignal match_signal;
  detail::WriterMatchListener pose_matches{match_signal}, sparse_matches{match_signal}, dense_matches{match_signal};

  std::unique_ptr<Stage<StampedPose>> pose_lane;
  std::unique_ptr<Stage<Keyframes>> keyframes_lane;
  std::unique_ptr<Stage<StampedCloud>> sparse_lane, dense_lane;
  std::unique_ptr<Stage<Status>> status_lane;

  std::mutex command_mutex;  // guards the handler, in_progress and the reply cache
  std::function<CommandReply(const Command&)> command_handler;
  std::set<std::pair<std::string, std::uint64_t>> in_progress;
  std::map<std::pair<std::string, std::uint64_t>, CommandReply> reply_cache;
  std::deque<std::pair<std::string, std::uint64_t>> reply_order;
  std::unique_ptr<Stage<Command>> commands;  // one command at a time, in arrival order
  std::mutex reply_mutex;
};

SlamPublisher::SlamPublisher(const DdsOptions& options) : impl_(std::make_unique<Impl>(options)) {}
SlamPublisher::~SlamPublisher() = default;

void SlamPublisher::publish_pose(const StampedPose& T_w_c) {
  check_stamp(T_w_c.timestamp, "publish_pose");
  impl_->pose_lane->post(T_w_c);
}

void SlamPublisher::publish_keyframes(double stamp, const Trajectory& keyframes) {
  check_stamp(stamp, "publish_keyframes");
  for (const auto& k : keyframes) check_stamp(k.timestamp, "publish_keyframes (a keyframe)");
  impl_->keyframes_lane->post({stamp, keyframes});
}

void SlamPublisher::publish_sparse_map(double stamp, const PointCloud& cloud) {
  publish_sparse_map(stamp, std::make_shared<const PointCloud>(cloud));
}
void SlamPublisher::publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (!cloud) throw InputError("publish_sparse_map: null cloud");
  check_stamp(stamp, "publish_sparse_map");
  impl_->sparse_lane->post({stamp, std::move(cloud)});
}

void SlamPublisher::publish_dense_cloud(double stamp, const PointCloud& cloud) {
  publish_dense_cloud(stamp, std::make_shared<const PointCloud>(cloud));
}
void SlamPublisher::publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (!cloud) throw InputError("publish_dense_cloud: null cloud");
  check_stamp(stamp, "publish_dense_cloud");
  impl_->dense_lane->post({stamp, std::move(cloud)});
}

void SlamPublisher::publish_status(const Status& status) {
  check_stamp(status.stamp, "publish_status");
  impl_->status_lane->post(status);
}

void SlamPublisher::on_command(std::function<CommandReply(const Command&)> handler) {
  std::lock_guard lock(impl_->command_mutex);
  impl_->command_handler = std::move(handler);
}

std::size_t SlamPublisher::pose_subscribers() const {
  return static_cast<std::size_t>(std::max(0, impl_->pose_matches.count()));
}
std::size_t SlamPublisher::cloud_subscribers() const {
  return static_cast<std::size_t>(std::max(0, impl_->dense_matches.count()));
}

bool SlamPublisher::wait_for_subscribers(std::size_t count, std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->match_signal.mutex);
  return impl_->match_signal.changed.wait_for(lock, timeout, [&] {
    return pose_subscribers() >= count && cloud_subscribers() >= count;
  });
}

bool SlamPublisher::wait_for_acknowledgments(std::chrono::milliseconds timeout) {
  return impl_->wait_for_acks(timeout);
}

std::uint64_t SlamPublisher::replaced_samples() const {
  return impl_->pose_lane->replaced() + impl_->keyframes_lane->replaced() + impl_->sparse_lane->replaced() +
         impl_->dense_lane->replaced() + impl_->status_lane->replaced();
}

}  // namespace qdslam::transport
