// Internal to transport: small helpers shared by SlamPublisher and SlamSubscriber for creating
// topics, writers and readers and for tracking how many endpoints matched.
#pragma once

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <string>

#include "core/base/error.hpp"
#include "transport/dds_setup.hpp"

namespace qdslam::transport::detail {

using ReturnCode = eprosima::fastrtps::types::ReturnCode_t;

// One condition variable per participant wrapper, signalled whenever any match count changes,
// so waits for discovery need no polling.
struct MatchSignal {
  std::mutex mutex;
  std::condition_variable changed;
  void notify() {
    { std::lock_guard lock(mutex); }
    changed.notify_all();
  }
};

class WriterMatchListener : public dds::DataWriterListener {
 public:
  explicit WriterMatchListener(MatchSignal& signal) : signal_(signal) {}
  void on_publication_matched(dds::DataWriter*, const dds::PublicationMatchedStatus& info) override {
    count_.store(info.current_count);
    if (info.current_count_change > 0) matches_.fetch_add(1);
    signal_.notify();
  }
  int count() const { return count_.load(); }
  // Total matches ever seen (a new reader bumps it even if another left at the same time).
  int matches() const { return matches_.load(); }

 private:
  MatchSignal& signal_;
  std::atomic<int> count_{0}, matches_{0};
};

// Registers T (a fastddsgen PubSubType) under its ROS 2 name unless already registered.
template <class PubSubType>
std::string register_type(dds::DomainParticipant& participant) {
  dds::TypeSupport type(new PubSubType());
  const std::string name = type.get_type_name();
  if (participant.find_type(name).empty() && type.register_type(&participant) != ReturnCode::RETCODE_OK)
    throw Error("Fast DDS refused to register type " + name);
  return name;
}

inline dds::Topic* make_topic(dds::DomainParticipant& participant, const std::string& topic, const std::string& type) {
  dds::Topic* t = participant.create_topic(topic, type, dds::TOPIC_QOS_DEFAULT);
  if (t == nullptr) throw Error("Fast DDS could not create topic " + topic + " (" + type + ")");
  return t;
}

inline dds::DataWriter* make_writer(dds::Publisher& publisher, dds::Topic* topic, TopicKind kind,
                                    dds::DataWriterListener* listener, bool cloud_rate_limited = false) {
  dds::DataWriter* w = publisher.create_datawriter(topic, writer_qos(publisher, kind, cloud_rate_limited), listener);
  if (w == nullptr) throw Error("Fast DDS could not create a writer on " + topic->get_name());
  return w;
}

inline dds::DataReader* make_reader(dds::Subscriber& subscriber, dds::Topic* topic, TopicKind kind,
                                    dds::DataReaderListener* listener) {
  dds::DataReader* r = subscriber.create_datareader(topic, reader_qos(subscriber, kind), listener);
  if (r == nullptr) throw Error("Fast DDS could not create a reader on " + topic->get_name());
  return r;
}

}  // namespace qdslam::transport::detail
