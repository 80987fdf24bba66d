// CloudPubSubType (PointCloud straight to/from CDR) against the fastddsgen PointCloud2 type:
// same name, byte-identical payloads, and each decodes the other's.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "sensor_msgs/msg/PointCloud2PubSubTypes.h"
#include "transport/cloud_type.hpp"
#include "transport/wire.hpp"

namespace qdslam::transport {
namespace {

using eprosima::fastrtps::rtps::SerializedPayload_t;

std::shared_ptr<PointCloud> cloud_with(std::size_t n, bool normals, bool colors, bool confidence) {
  auto c = std::make_shared<PointCloud>();
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c->points.emplace_back(f, -0.5f * f, 100.0f + f);
    if (normals) c->normals.emplace_back(0.0f, 1.0f, 0.0f);
    if (colors) c->colors.push_back({static_cast<std::uint8_t>(i), 2, 3});
  }
  if (confidence) c->scalars.push_back({"confidence", std::vector<float>(n, 0.25f)});
  return c;
}

std::vector<std::uint8_t> bytes(const SerializedPayload_t& p) { return {p.data, p.data + p.length}; }

class CloudTypeAgainstGenerated : public ::testing::TestWithParam<std::tuple<std::size_t, bool, bool, bool, const char*>> {};

TEST_P(CloudTypeAgainstGenerated, PayloadsAreByteIdentical) {
  const auto [n, normals, colors, confidence, frame] = GetParam();
  const auto cloud = cloud_with(n, normals, colors, confidence);
  detail::CloudWireSample sample{12.75, frame, cloud, {}};
  detail::CloudPubSubType custom;
  sensor_msgs::msg::dds_::PointCloud2_PubSubType generated;
  EXPECT_STREQ(custom.getName(), generated.getName());

  SerializedPayload_t ours(custom.getSerializedSizeProvider(&sample)());
  ASSERT_TRUE(custom.serialize(&sample, &ours));
  EXPECT_EQ(ours.length, detail::cloud_serialized_size(sample)) << "size provider is exact";

  wire::PointCloud2Msg msg;
  wire::to_point_cloud2(12.75, *cloud, frame, msg);
  SerializedPayload_t theirs(generated.getSerializedSizeProvider(&msg)());
  ASSERT_TRUE(generated.serialize(&msg, &theirs));
  EXPECT_EQ(bytes(ours), bytes(theirs));

  // Decoding the generated type's payload with ours, and ours with the generated one.
  detail::CloudWireSample decoded;
  ASSERT_TRUE(custom.deserialize(&theirs, &decoded));
  EXPECT_DOUBLE_EQ(decoded.stamp, 12.75);
  EXPECT_EQ(decoded.frame_id, frame);
  EXPECT_EQ(decoded.decoded.points, cloud->points);
  EXPECT_EQ(decoded.decoded.normals, cloud->normals);
  EXPECT_EQ(decoded.decoded.colors, cloud->colors);
  ASSERT_EQ(decoded.decoded.scalars.size(), cloud->scalars.size());
  wire::PointCloud2Msg back;
  ASSERT_TRUE(generated.deserialize(&ours, &back));
  EXPECT_EQ(back, msg);
}

using LayoutParam = std::tuple<std::size_t, bool, bool, bool, const char*>;

std::string layout_name(const ::testing::TestParamInfo<LayoutParam>& p) {
  const auto& [n, normals, colors, confidence, frame] = p.param;
  std::string name = "n";
  name += std::to_string(n);
  if (normals) name += "_normals";
  if (colors) name += "_rgb";
  if (confidence) name += "_confidence";
  name += "_frame";
  name += std::to_string(std::strlen(frame));
  return name;
}

INSTANTIATE_TEST_SUITE_P(Layouts, CloudTypeAgainstGenerated,
                         ::testing::Values(LayoutParam{0, false, false, false, ""},
                                           LayoutParam{1, false, false, false, "m"},
                                           LayoutParam{7, false, true, false, "map"},
                                           LayoutParam{33, true, true, true, "map"},
                                           LayoutParam{5, true, false, true, "world_frame"}),
                         layout_name);

TEST(CloudType, TruncatedPayloadIsRejected) {
  detail::CloudWireSample sample{1.0, "map", cloud_with(10, true, true, true), {}};
  detail::CloudPubSubType type;
  SerializedPayload_t p(type.getSerializedSizeProvider(&sample)());
  ASSERT_TRUE(type.serialize(&sample, &p));
  for (std::uint32_t cut : {p.length - 1, p.length - 200, 40u, 6u}) {
    SerializedPayload_t shorter(p.length);
    std::memcpy(shorter.data, p.data, cut);
    shorter.length = cut;
    detail::CloudWireSample out;
    EXPECT_FALSE(type.deserialize(&shorter, &out)) << "cut at " << cut;
  }
}

TEST(CloudType, TooSmallPayloadBufferFailsToSerialize) {
  detail::CloudWireSample sample{1.0, "map", cloud_with(100, false, true, false), {}};
  detail::CloudPubSubType type;
  SerializedPayload_t p(type.getSerializedSizeProvider(&sample)() - 10);
  EXPECT_FALSE(type.serialize(&sample, &p));
}

}  // namespace
}  // namespace qdslam::transport
