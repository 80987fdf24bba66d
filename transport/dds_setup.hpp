// Internal to transport: DomainParticipant creation from DdsOptions (profiles or built-in
// transports), topic names and the QoS of every topic, in one place so that publisher and
// subscriber can never disagree.
#pragma once

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <string>

#include "transport/slam_topics.hpp"

namespace qdslam::transport::detail {

namespace dds = eprosima::fastdds::dds;

// What a topic carries decides its QoS (docs/transport.md has the table).
enum class TopicKind { kPose, kTf, kKeyframes, kCloud, kStatus, kCommand, kCommandReply };

// Shared-memory segment per participant in the built-in setup. The segment holds what a
// participant SENDS: a publisher of large clouds needs room for the samples in flight, a
// subscriber only sends acknowledgements and commands. (Creating a segment costs ~12 ms per MB
// here, so the big one is not made for every client.)
constexpr std::uint32_t kPublisherShmSegmentBytes = 64u * 1024u * 1024u;
constexpr std::uint32_t kSubscriberShmSegmentBytes = 1u * 1024u * 1024u;

// Creates the participant (load_profiles() first; then the profile file / participant profile,
// or the built-in SHM + UDPv4 setup; loopback_only forces the loopback transports).
// Throws IoError for a missing profile file, ConfigError for an unknown profile or bad option,
// Error when Fast DDS refuses to create the participant.
dds::DomainParticipant* create_participant(const DdsOptions& options, const std::string& name,
                                          std::uint32_t shm_segment_bytes);
// Deletes every entity of the participant, then the participant. Never throws.
void destroy_participant(dds::DomainParticipant* participant) noexcept;

// "rt/<ns>/<leaf>", or "rt/<leaf>" for global topics (tf). Throws ConfigError for a namespace
// with characters outside [A-Za-z0-9_/].
std::string topic_name(const DdsOptions& options, const std::string& leaf);
std::string global_topic_name(const std::string& leaf);

// cloud_rate_limited: the participant was created with DdsOptions::cloud_rate_limit_mbps > 0;
// cloud and keyframe writers then publish asynchronously through its flow controller.
dds::DataWriterQos writer_qos(const dds::Publisher& publisher, TopicKind kind, bool cloud_rate_limited = false);
dds::DataReaderQos reader_qos(const dds::Subscriber& subscriber, TopicKind kind);

}  // namespace qdslam::transport::detail
