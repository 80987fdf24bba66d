// Participant creation and the QoS table (see dds_setup.hpp, docs/transport.md).
#include "transport/dds_setup.hpp"

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/flowcontrol/FlowControllerDescriptor.hpp>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <filesystem>
#include <algorithm>
#include <memory>

#include "core/base/error.hpp"
#include "core/base/log.hpp"

namespace qdslam::transport::detail {
namespace {

using eprosima::fastdds::rtps::SharedMemTransportDescriptor;
using eprosima::fastdds::rtps::UDPv4TransportDescriptor;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;

// 4 MB UDP socket buffers: what worked for 16 MB clouds on loopback (dependencies.md).
constexpr std::uint32_t kSocketBufferBytes = 4u * 1024u * 1024u;
// Participants per host reachable through unicast initial peers (Fast DDS default: 4). Tests
// and the benchmark run a publisher, several subscribers and a second vendor on one host.
constexpr std::uint32_t kInitialPeersRange = 16;
constexpr std::uint32_t kInitialAnnouncements = 20;
constexpr std::uint32_t kInitialAnnouncementPeriodNs = 150'000'000;
// Rate-limited cloud writers send at most rate x 5 ms per 5 ms: short periods keep the bursts
// under a 4 MB socket receive buffer (the Linux default rmem_max here) at any sensible rate.
constexpr char kCloudFlowController[] = "qdslam_cloud_flow";
constexpr std::uint64_t kCloudFlowPeriodMs = 5;

void set_transports(dds::DomainParticipantQos& qos, const std::vector<std::string>& allowlist,
                    const std::vector<std::string>& peers, std::uint32_t shm_segment_bytes) {
  auto shm = std::make_shared<SharedMemTransportDescriptor>();
  shm->segment_size(shm_segment_bytes);
  auto udp = std::make_shared<UDPv4TransportDescriptor>();
  udp->sendBufferSize = kSocketBufferBytes;
  udp->receiveBufferSize = kSocketBufferBytes;
  udp->maxInitialPeersRange = kInitialPeersRange;
  for (const auto& ip : allowlist) {
    if (!IPLocator::isIPv4(ip))
      throw ConfigError("dds interface_allowlist: '" + ip + "' is not an IPv4 address (allowed: dotted quad)");
    udp->interfaceWhiteList.push_back(ip);
  }
  auto& transport = qos.transport();
  transport.user_transports.clear();
  transport.user_transports.push_back(shm);
  transport.user_transports.push_back(udp);
  transport.use_builtin_transports = false;
  transport.send_socket_buffer_size = kSocketBufferBytes;
  transport.listen_socket_buffer_size = kSocketBufferBytes;

  auto& builtin = qos.wire_protocol().builtin;
  builtin.initialPeersList.clear();
  for (const auto& ip : peers) {
    if (!IPLocator::isIPv4(ip))
      throw ConfigError("dds initial_peers: '" + ip + "' is not an IPv4 address (allowed: dotted quad)");
    Locator_t peer;
    IPLocator::setIPv4(peer, ip);
    builtin.initialPeersList.push_back(peer);
  }
  // Fast DDS announces a new participant 5 times in 0.5 s, then every 3 s. On a loaded 2-core
  // host a participant that takes longer than that to come up missed the burst and discovery
  // took ~3 s; a 3 s burst (measured: discovery < 0.15 s under full CPU load) costs a few small
  // packets.
  builtin.discovery_config.initial_announcements.count = kInitialAnnouncements;
  builtin.discovery_config.initial_announcements.period = eprosima::fastrtps::Duration_t(0, kInitialAnnouncementPeriodNs);
}

void check_domain(int domain_id) {
  // 232 is the last domain whose RTPS ports fit in 16 bits with the default port mapping.
  if (domain_id < 0 || domain_id > 232)
    throw ConfigError("dds domain_id = " + std::to_string(domain_id) + ": allowed 0..232");
}

}  // namespace

dds::DomainParticipant* create_participant(const DdsOptions& options, const std::string& name,
                                          std::uint32_t shm_segment_bytes) {
  check_domain(options.domain_id);
  if (options.world_frame.empty() || options.camera_frame.empty())
    throw ConfigError("dds world_frame / camera_frame: must not be empty (got '" + options.world_frame + "' / '" +
                      options.camera_frame + "')");
  auto* factory = dds::DomainParticipantFactory::get_instance();
  // Without this call Fast DDS ignores XML profiles (and the FASTRTPS_DEFAULT_PROFILES_FILE
  // a deployment sets) when we ask for the default QoS below.
  if (factory->load_profiles() != ReturnCode_t::RETCODE_OK)
    throw ConfigError("Fast DDS default XML profiles (FASTRTPS_DEFAULT_PROFILES_FILE or "
                      "DEFAULT_FASTRTPS_PROFILES.xml in the working directory) failed to load");

  dds::DomainParticipantQos qos;
  if (!options.profile_file.empty()) {
    if (!std::filesystem::is_regular_file(options.profile_file))
      throw IoError("DDS profile file '" + options.profile_file + "' does not exist");
    if (factory->load_XML_profiles_file(options.profile_file) != ReturnCode_t::RETCODE_OK)
      throw IoError("DDS profile file '" + options.profile_file + "' is not a valid Fast DDS XML profile file");
  }
  if (!options.participant_profile.empty()) {
    if (factory->get_participant_qos_from_profile(options.participant_profile, qos) != ReturnCode_t::RETCODE_OK)
      throw ConfigError("dds participant_profile = '" + options.participant_profile + "': no such participant "
                        "profile in " + (options.profile_file.empty() ? std::string("the loaded XML profiles")
                                                                      : "'" + options.profile_file + "'"));
  } else {
    qos = factory->get_default_participant_qos();
    if (options.profile_file.empty() || !options.interface_allowlist.empty() || !options.initial_peers.empty())
      set_transports(qos, options.interface_allowlist, options.initial_peers, shm_segment_bytes);
  }
  if (options.loopback_only) set_transports(qos, {"127.0.0.1"}, {"127.0.0.1"}, shm_segment_bytes);
  if (options.cloud_rate_limit_mbps < 0.0 || options.cloud_rate_limit_mbps > 100000.0)
    throw ConfigError("dds cloud_rate_limit_mbps = " + std::to_string(options.cloud_rate_limit_mbps) +
                      ": allowed 0 (no limit) .. 100000 MB/s");
  if (options.cloud_rate_limit_mbps > 0.0) {
    auto fc = std::make_shared<eprosima::fastdds::rtps::FlowControllerDescriptor>();
    fc->name = kCloudFlowController;
    fc->scheduler = eprosima::fastdds::rtps::FlowControllerSchedulerPolicy::FIFO;
    fc->period_ms = kCloudFlowPeriodMs;
    fc->max_bytes_per_period = std::max<std::int32_t>(
        1, static_cast<std::int32_t>(options.cloud_rate_limit_mbps * 1e6 * static_cast<double>(kCloudFlowPeriodMs) / 1000.0));
    qos.flow_controllers().push_back(fc);
  }
  qos.name(name);

  dds::DomainParticipant* participant = factory->create_participant(static_cast<dds::DomainId_t>(options.domain_id), qos);
  if (participant == nullptr)
    throw Error("Fast DDS could not create a participant on domain " + std::to_string(options.domain_id) +
                (options.participant_profile.empty() ? std::string() : " with profile '" + options.participant_profile + "'"));
  qdslam::log().debug("dds: participant '{}' on domain {} ({})", name, options.domain_id,
              options.loopback_only ? "loopback only"
                                    : (options.participant_profile.empty() ? "built-in transports"
                                                                           : "profile " + options.participant_profile));
  return participant;
}

void destroy_participant(dds::DomainParticipant* participant) noexcept {
  if (participant == nullptr) return;
  participant->delete_contained_entities();
  dds::DomainParticipantFactory::get_instance()->delete_participant(participant);
}

std::string global_topic_name(const std::string& leaf) { return "rt/" + leaf; }

std::string topic_name(const DdsOptions& options, const std::string& leaf) {
  std::string ns = options.topic_namespace;
  for (char c : ns) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '/';
    if (!ok)
      throw ConfigError("dds topic_namespace = '" + options.topic_namespace +
                        "': allowed characters are letters, digits, '_' and '/'");
  }
  while (!ns.empty() && ns.front() == '/') ns.erase(ns.begin());
  while (!ns.empty() && ns.back() == '/') ns.pop_back();
  return ns.empty() ? "rt/" + leaf : "rt/" + ns + "/" + leaf;
}

dds::DataWriterQos writer_qos(const dds::Publisher& publisher, TopicKind kind, bool cloud_rate_limited) {
  dds::DataWriterQos qos = publisher.get_default_datawriter_qos();
  qos.reliability().kind = dds::RELIABLE_RELIABILITY_QOS;
  qos.history().kind = dds::KEEP_LAST_HISTORY_QOS;
  qos.durability().kind = dds::VOLATILE_DURABILITY_QOS;
  qos.publish_mode().kind = dds::SYNCHRONOUS_PUBLISH_MODE;
  // A keep-last writer never waits for acknowledgements; this only bounds the wait for a free
  // payload / shared-memory buffer when a reader holds them all.
  qos.reliability().max_blocking_time = eprosima::fastrtps::Duration_t(0, 20'000'000);
  // Frequent heartbeats let a reader that lost a fragment ask for it quickly, and fix the
  // CycloneDDS first-large-sample drop (dependencies.md).
  qos.reliable_writer_qos().times.heartbeatPeriod = eprosima::fastrtps::Duration_t(0, 100'000'000);
  switch (kind) {
    case TopicKind::kPose:
    case TopicKind::kTf:
      // A burst from the pose queue stays repairable for UDP readers that lost a packet.
      qos.history().depth = 32;
      break;
    case TopicKind::kKeyframes:
    case TopicKind::kCloud:
      qos.history().depth = 1;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      qos.reliability().max_blocking_time = eprosima::fastrtps::Duration_t(0, 200'000'000);
      qos.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
      if (cloud_rate_limited) {
        qos.publish_mode().kind = dds::ASYNCHRONOUS_PUBLISH_MODE;
        qos.publish_mode().flow_controller_name = kCloudFlowController;
      }
      break;
    case TopicKind::kStatus:
      qos.history().depth = 1;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      break;
    case TopicKind::kCommand:
      qos.history().depth = 16;
      break;
    case TopicKind::kCommandReply:
      // Transient-local: a client whose reader matched after the reply went out still gets it.
      qos.history().depth = 16;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      break;
  }
  return qos;
}

dds::DataReaderQos reader_qos(const dds::Subscriber& subscriber, TopicKind kind) {
  dds::DataReaderQos qos = subscriber.get_default_datareader_qos();
  qos.reliability().kind = dds::RELIABLE_RELIABILITY_QOS;
  qos.history().kind = dds::KEEP_LAST_HISTORY_QOS;
  qos.durability().kind = dds::VOLATILE_DURABILITY_QOS;
  switch (kind) {
    case TopicKind::kPose:
    case TopicKind::kTf:
      // Room for a burst while the listener thread waits for a CPU (keep-last drops the oldest).
      qos.history().depth = 100;
      break;
    case TopicKind::kKeyframes:
    case TopicKind::kCloud:
      qos.history().depth = 1;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      qos.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
      break;
    case TopicKind::kStatus:
      qos.history().depth = 4;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      break;
    case TopicKind::kCommand:
      qos.history().depth = 32;
      break;
    case TopicKind::kCommandReply:
      qos.history().depth = 32;
      qos.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
      break;
  }
  return qos;
}

}  // namespace qdslam::transport::detail
