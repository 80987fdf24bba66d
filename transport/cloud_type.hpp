// Internal to transport (and its tests): sensor_msgs/PointCloud2 as a Fast DDS type that
// serializes straight from a PointCloud into the CDR payload and deserializes straight from the
// payload into a PointCloud. Same registered name and byte-identical CDR (XCDR1) as the
// fastddsgen type, so every other PointCloud2 participant (ROS 2, Cyclone, the generated type)
// interoperates; it only skips the intermediate 16-32 MB PointCloud2 data vector on each side
// (one full copy per side, and its page faults).
#pragma once

#include <fastdds/dds/topic/TopicDataType.hpp>

#include <memory>
#include <string>

#include "core/geometry/point_cloud.hpp"

namespace qdslam::transport::detail {

// The sample a cloud writer writes and a cloud reader takes.
struct CloudWireSample {
  double stamp = 0;
  std::string frame_id;
  std::shared_ptr<const PointCloud> source;  // writing: the cloud to pack
  PointCloud decoded;                        // reading: filled in place (capacity reused)
};

class CloudPubSubType : public eprosima::fastdds::dds::TopicDataType {
 public:
  CloudPubSubType();
  bool serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) override;
  // False (sample dropped by Fast DDS) for a truncated payload; a well-formed PointCloud2 whose
  // layout we cannot read (big-endian data, no x/y/z) also returns false, with a log line.
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override;
  std::function<uint32_t()> getSerializedSizeProvider(void* data) override;
  void* createData() override;
  void deleteData(void* data) override;
  bool getKey(void* data, eprosima::fastrtps::rtps::InstanceHandle_t* handle, bool force_md5 = false) override;
};

// Exact CDR size (with the 4-byte encapsulation header) of the PointCloud2 for this sample.
std::uint32_t cloud_serialized_size(const CloudWireSample& sample);

}  // namespace qdslam::transport::detail
