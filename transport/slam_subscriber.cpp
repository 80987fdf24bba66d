// SlamSubscriber: a client's view of the server's topics, and the command/reply round trip.
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <unistd.h>

#include <array>
#include <map>
#include <random>

#include "geometry_msgs/msg/PoseStampedPubSubTypes.h"
#include "nav_msgs/msg/PathPubSubTypes.h"
#include "qdslam_msgs/msg/CommandPubSubTypes.h"
#include "qdslam_msgs/msg/CommandReplyPubSubTypes.h"
#include "qdslam_msgs/msg/StatusPubSubTypes.h"
#include "core/base/log.hpp"
#include "transport/cloud_type.hpp"
#include "transport/dds_entities.hpp"
#include "transport/slam_topics.hpp"
#include "transport/wire.hpp"

namespace qdslam::transport {

using detail::ReturnCode;
using detail::TopicKind;
namespace dds = eprosima::fastdds::dds;

namespace {

// How long call() waits for a reply before sending the same request again (the server answers
// a resend from its reply cache, so a command is never executed twice).
constexpr auto kResendInterval = std::chrono::milliseconds(500);

// Request ids start at a random point so that two clients using the same client_id (two runs
// of qdslam-ctl) never collide in the server's reply cache.
std::uint64_t random_request_base() {
  std::random_device rd;
  return ((static_cast<std::uint64_t>(rd()) << 32) | rd()) & 0x0000FFFFFFFFFFFFull;
}

std::string default_client_id() {
  static std::atomic<unsigned> counter{0};
  std::array<char, 256> host{};
  if (gethostname(host.data(), host.size() - 1) != 0) host[0] = '\0';
  return std::string(host.data()) + "-" + std::to_string(getpid()) + "-" + std::to_string(counter.fetch_add(1));
}

// Takes every sample of Msg, converts it with Convert and hands it to the user's callback.
// Until a callback is set, samples stay in the reader's history (a transient-local cloud that
// arrives during construction is delivered when on_dense_cloud() is called, not dropped).
// Conversion errors (a malformed cloud from a foreign publisher) are logged, not thrown into
// Fast DDS. A callback must not set this reader's callback again (it runs under take_mutex_).
template <class Msg, class Value>
class Reader : public dds::DataReaderListener {
 public:
  // Fills the reused value (a cloud keeps its arrays' capacity from one sample to the next).
  using Convert = std::function<void(Msg&, Value&)>;
  Reader(detail::MatchSignal& signal, Convert convert) : signal_(signal), convert_(std::move(convert)) {}

  void attach(dds::DataReader* reader) { reader_ = reader; }

  void set_callback(std::function<void(const Value&)> cb) {
    {
      std::lock_guard lock(mutex_);
      callback_ = std::make_shared<const std::function<void(const Value&)>>(std::move(cb));
    }
    if (reader_ != nullptr) drain(reader_);
  }
  int count() const { return count_.load(); }

  void on_subscription_matched(dds::DataReader*, const dds::SubscriptionMatchedStatus& info) override {
    count_.store(info.current_count);
    signal_.notify();
  }

  void on_data_available(dds::DataReader* reader) override { drain(reader); }

 private:
  void drain(dds::DataReader* reader) {
    std::lock_guard take_lock(take_mutex_);
    {
      std::lock_guard lock(mutex_);
      if (!callback_ || !*callback_) return;
    }
    dds::SampleInfo info;
    while (reader->take_next_sample(&msg_, &info) == ReturnCode::RETCODE_OK) {
      if (!info.valid_data) continue;
      std::shared_ptr<const std::function<void(const Value&)>> cb;
      {
        std::lock_guard lock(mutex_);
        cb = callback_;
      }
      if (!cb || !*cb) continue;
      try {
        convert_(msg_, value_);
        (*cb)(value_);
      } catch (const std::exception& e) {
        qdslam::log().warn("dds: dropped a sample on {}: {}", reader->get_topicdescription()->get_name(), e.what());
      }
    }
  }

  detail::MatchSignal& signal_;
  Convert convert_;
  Msg msg_;      // reused: a cloud's data buffer keeps its capacity between samples
  Value value_;  // reused likewise; callbacks get a const reference valid during the call
  dds::DataReader* reader_ = nullptr;
  std::mutex take_mutex_, mutex_;
  std::shared_ptr<const std::function<void(const Value&)>> callback_;
  std::atomic<int> count_{0};
};

struct Stamped {
  double stamp = 0;
  Trajectory poses;
};
struct StampedCloud {
  double stamp = 0;
  PointCloud cloud;
};

}  // namespace

struct SlamSubscriber::Impl {
  Impl(const DdsOptions& o, std::string id)
      : options(o), client_id(id.empty() ? default_client_id() : std::move(id)), next_request_id(random_request_base()) {
    participant = detail::create_participant(options, "qdslam-client " + client_id, detail::kSubscriberShmSegmentBytes);
    try {
      build();
    } catch (...) {
      detail::destroy_participant(participant);
      throw;
    }
  }
  ~Impl() { detail::destroy_participant(participant); }

  void build() {
    const auto pose_type = detail::register_type<geometry_msgs::msg::dds_::PoseStamped_PubSubType>(*participant);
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
    pose.attach(detail::make_reader(*subscriber, topic("camera_pose", pose_type), TopicKind::kPose, &pose));
    keyframes.attach(detail::make_reader(*subscriber, topic("keyframes", path_type), TopicKind::kKeyframes, &keyframes));
    sparse.attach(detail::make_reader(*subscriber, topic("sparse_map", cloud_type), TopicKind::kCloud, &sparse));
    dense.attach(detail::make_reader(*subscriber, topic("dense_cloud", cloud_type), TopicKind::kCloud, &dense));
    status.attach(detail::make_reader(*subscriber, topic("status", status_type), TopicKind::kStatus, &status));
    replies.attach(detail::make_reader(*subscriber, topic("command_reply", reply_type), TopicKind::kCommandReply, &replies));
    command_writer = detail::make_writer(*publisher, topic("command", command_type), TopicKind::kCommand, &command_matches);

    replies.set_callback([this](const CommandReply& r) {
      if (r.client_id != client_id) return;  // another client's reply (the reply topic is shared)
      {
        std::lock_guard lock(call_mutex);
        auto it = pending.find(r.request_id);
        if (it == pending.end() || it->second) return;
        it->second = r;
      }
      call_done.notify_all();
    });
  }

  std::optional<CommandReply> call(const std::string& command, const std::string& argument,
                                   std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    {
      std::unique_lock lock(signal.mutex);
      if (!signal.changed.wait_until(lock, deadline, [&] { return command_matches.count() > 0 && replies.count() > 0; }))
        return std::nullopt;
    }
    Command c;
    c.client_id = client_id;
    c.command = command;
    c.argument = argument;
    std::unique_lock lock(call_mutex);
    c.request_id = ++next_request_id;
    pending[c.request_id] = std::nullopt;
    std::optional<CommandReply> result;
    while (!result) {
      lock.unlock();
      auto msg = wire::to_command(c);
      const bool written = command_writer->write(&msg);
      lock.lock();
      if (!written) qdslam::log().warn("dds: command '{}' (request {}) could not be written", command, c.request_id);
      const auto next_try = std::min(deadline, std::chrono::steady_clock::now() + kResendInterval);
      call_done.wait_until(lock, next_try, [&] { return pending[c.request_id].has_value(); });
      result = pending[c.request_id];
      if (!result && std::chrono::steady_clock::now() >= deadline) break;
    }
    pending.erase(c.request_id);
    return result;
  }

  DdsOptions options;
  std::string client_id;
  dds::DomainParticipant* participant = nullptr;
  dds::Publisher* publisher = nullptr;
  dds::Subscriber* subscriber = nullptr;
  dds::DataWriter* command_writer = nullptr;
  detail::MatchSignal signal;
  detail::WriterMatchListener command_matches{signal};
  // The decoded cloud is swapped, not copied: both buffers keep their capacity.
  static void to_cloud(detail::CloudWireSample& m, StampedCloud& out) {
    out.stamp = m.stamp;
    std::swap(out.cloud, m.decoded);
  }
  Reader<wire::PoseStampedMsg, StampedPose> pose{
      signal, [](const wire::PoseStampedMsg& m, StampedPose& out) { out = wire::from_pose_stamped(m); }};
  Reader<wire::PathMsg, Stamped> keyframes{signal, [](const wire::PathMsg& m, Stamped& out) {
    out = Stamped{wire::from_time(m.header().stamp()), wire::from_path(m)};
  }};
  Reader<detail::CloudWireSample, StampedCloud> sparse{signal, to_cloud};
  Reader<detail::CloudWireSample, StampedCloud> dense{signal, to_cloud};
  Reader<wire::StatusMsg, Status> status{signal, [](const wire::StatusMsg& m, Status& out) { out = wire::from_status(m); }};
  Reader<wire::CommandReplyMsg, CommandReply> replies{
      signal, [](const wire::CommandReplyMsg& m, CommandReply& out) { out = wire::from_reply(m); }};

  std::mutex call_mutex;
  std::condition_variable call_done;
  std::uint64_t next_request_id = 0;
  std::map<std::uint64_t, std::optional<CommandReply>> pending;
};

SlamSubscriber::SlamSubscriber(const DdsOptions& options, std::string client_id)
    : impl_(std::make_unique<Impl>(options, std::move(client_id))) {}
SlamSubscriber::~SlamSubscriber() = default;

void SlamSubscriber::on_pose(std::function<void(const StampedPose&)> cb) { impl_->pose.set_callback(std::move(cb)); }

void SlamSubscriber::on_keyframes(std::function<void(double stamp, const Trajectory&)> cb) {
  impl_->keyframes.set_callback([cb = std::move(cb)](const Stamped& s) { cb(s.stamp, s.poses); });
}
void SlamSubscriber::on_sparse_map(std::function<void(double stamp, const PointCloud&)> cb) {
  impl_->sparse.set_callback([cb = std::move(cb)](const StampedCloud& s) { cb(s.stamp, s.cloud); });
}
void SlamSubscriber::on_dense_cloud(std::function<void(double stamp, const PointCloud&)> cb) {
  impl_->dense.set_callback([cb = std::move(cb)](const StampedCloud& s) { cb(s.stamp, s.cloud); });
}
void SlamSubscriber::on_status(std::function<void(const Status&)> cb) { impl_->status.set_callback(std::move(cb)); }

std::optional<CommandReply> SlamSubscriber::call(const std::string& command, const std::string& argument,
                                                 std::chrono::milliseconds timeout) {
  return impl_->call(command, argument, timeout);
}

bool SlamSubscriber::wait_for_server(std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->signal.mutex);
  return impl_->signal.changed.wait_for(lock, timeout, [&] {
    return impl_->pose.count() > 0 && impl_->command_matches.count() > 0 && impl_->replies.count() > 0;
  });
}

const std::string& SlamSubscriber::client_id() const { return impl_->client_id; }

}  // namespace qdslam::transport
