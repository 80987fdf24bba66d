// qdslam's topics seen by a plain Fast DDS participant using only the fastddsgen types, as any
// third-party (ROS 2) node would: rt/tf, and PointCloud2 in both directions (our CloudPubSubType
// on one side, the generated type on the other).
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <gtest/gtest.h>

#include "geometry_msgs/msg/PoseStampedPubSubTypes.h"
#include "sensor_msgs/msg/PointCloud2PubSubTypes.h"
#include "tf2_msgs/msg/TFMessagePubSubTypes.h"
#include "transport/dds_entities.hpp"
#include "transport/inbox.hpp"
#include "transport/slam_topics.hpp"
#include "transport/wire.hpp"

namespace qdslam::transport {
namespace {

namespace dds = eprosima::fastdds::dds;
using namespace std::chrono_literals;
using qdslam::testing::Inbox;

DdsOptions loopback() {
  DdsOptions o;
  o.domain_id = qdslam::testing::test_domain();
  o.loopback_only = true;
  return o;
}

// A bare participant with one reader or writer of a generated type.
class RawParticipant {
 public:
  RawParticipant() : participant_(detail::create_participant(loopback(), "raw", detail::kPublisherShmSegmentBytes)) {}
  ~RawParticipant() { detail::destroy_participant(participant_); }
  dds::DomainParticipant& get() { return *participant_; }

 private:
  dds::DomainParticipant* participant_;
};

template <class Msg>
class Collect : public dds::DataReaderListener {
 public:
  void on_data_available(dds::DataReader* reader) override {
    Msg m;
    dds::SampleInfo info;
    while (reader->take_next_sample(&m, &info) == detail::ReturnCode::RETCODE_OK)
      if (info.valid_data) inbox.push(m);
  }
  void on_subscription_matched(dds::DataReader*, const dds::SubscriptionMatchedStatus& s) override {
    matched.push(s.current_count);
  }
  Inbox<Msg> inbox;
  Inbox<int> matched;
};

TEST(RawDds, TfCarriesMapToCamera) {
  SlamPublisher pub(loopback());
  RawParticipant raw;
  auto* sub = raw.get().create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  const auto tf_type = detail::register_type<tf2_msgs::msg::dds_::TFMessage_PubSubType>(raw.get());
  Collect<wire::TfMsg> tf;
  ASSERT_NE(detail::make_reader(*sub, detail::make_topic(raw.get(), "rt/tf", tf_type), detail::TopicKind::kTf, &tf),
            nullptr);
  // Readers on camera_pose and dense_cloud, created after the tf reader: discovery announces
  // them in order over a reliable channel, so once the publisher matched these two (which it
  // reports), it has matched the tf reader too and a volatile tf sample will reach it.
  const auto pose_type = detail::register_type<geometry_msgs::msg::dds_::PoseStamped_PubSubType>(raw.get());
  const auto cloud_type = detail::register_type<sensor_msgs::msg::dds_::PointCloud2_PubSubType>(raw.get());
  Collect<wire::PoseStampedMsg> poses;
  Collect<wire::PointCloud2Msg> clouds;
  detail::make_reader(*sub, detail::make_topic(raw.get(), "rt/qdslam/camera_pose", pose_type), detail::TopicKind::kPose, &poses);
  detail::make_reader(*sub, detail::make_topic(raw.get(), "rt/qdslam/dense_cloud", cloud_type), detail::TopicKind::kCloud, &clouds);
  ASSERT_TRUE(tf.matched.wait_for(1));
  ASSERT_TRUE(pub.wait_for_subscribers(1, 10s));

  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(7, 8, 9);
  pub.publish_pose({1.0, T});
  ASSERT_TRUE(tf.inbox.wait_for(1));
  ASSERT_TRUE(poses.inbox.wait_for(1));
  EXPECT_EQ(poses.inbox.items().front().header().frame_id(), "map");
  ASSERT_GE(tf.inbox.size(), 1u);
  const auto msg = tf.inbox.items().front();
  ASSERT_EQ(msg.transforms().size(), 1u);
  EXPECT_EQ(msg.transforms()[0].header().frame_id(), "map");
  EXPECT_EQ(msg.transforms()[0].child_frame_id(), "camera");
  EXPECT_DOUBLE_EQ(msg.transforms()[0].transform().translation().z(), 9.0);
  EXPECT_DOUBLE_EQ(msg.transforms()[0].transform().rotation().w(), 1.0);
}

TEST(RawDds, GeneratedTypeReaderGetsOurDenseCloud) {
  SlamPublisher pub(loopback());
  PointCloud cloud;
  for (int i = 0; i < 1000; ++i) {
    cloud.points.emplace_back(static_cast<float>(i), 0.0f, 1.0f);
    cloud.colors.push_back({1, 2, 3});
    cloud.normals.emplace_back(0.0f, 0.0f, 1.0f);
  }
  cloud.scalars.push_back({"confidence", std::vector<float>(1000, 0.5f)});
  pub.publish_dense_cloud(5.0, cloud);  // transient-local: the late raw reader still gets it

  RawParticipant raw;
  const auto type = detail::register_type<sensor_msgs::msg::dds_::PointCloud2_PubSubType>(raw.get());
  auto* topic = detail::make_topic(raw.get(), "rt/qdslam/dense_cloud", type);
  Collect<wire::PointCloud2Msg> got;
  auto* sub = raw.get().create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  ASSERT_NE(detail::make_reader(*sub, topic, detail::TopicKind::kCloud, &got), nullptr);
  ASSERT_TRUE(got.inbox.wait_for(1));
  const auto msg = got.inbox.items().front();
  EXPECT_EQ(msg.header().frame_id(), "map");
  EXPECT_EQ(msg.width(), 1000u);
  EXPECT_EQ(msg.point_step(), 32u);
  const PointCloud back = wire::from_point_cloud2(msg);
  EXPECT_EQ(back.points, cloud.points);
  EXPECT_EQ(back.normals, cloud.normals);
}

TEST(RawDds, OurSubscriberReadsAGeneratedTypeCloud) {
  SlamSubscriber sub(loopback());
  Inbox<PointCloud> clouds;
  sub.on_sparse_map([&](double, const PointCloud& c) { clouds.push(c); });

  RawParticipant raw;
  const auto type = detail::register_type<sensor_msgs::msg::dds_::PointCloud2_PubSubType>(raw.get());
  auto* topic = detail::make_topic(raw.get(), "rt/qdslam/sparse_map", type);
  auto* publisher = raw.get().create_publisher(dds::PUBLISHER_QOS_DEFAULT);
  auto* writer = detail::make_writer(*publisher, topic, detail::TopicKind::kCloud, nullptr);
  PointCloud cloud;
  cloud.points = {{1, 2, 3}, {4, 5, 6}};
  cloud.colors = {Rgb{9, 8, 7}, Rgb{6, 5, 4}};
  wire::PointCloud2Msg msg;
  wire::to_point_cloud2(2.0, cloud, "map", msg);
  ASSERT_TRUE(writer->write(&msg));  // transient-local: delivered once the reader matches
  ASSERT_TRUE(clouds.wait_for(1));
  EXPECT_EQ(clouds.items().front().points, cloud.points);
  EXPECT_EQ(clouds.items().front().colors, cloud.colors);
}

}  // namespace
}  // namespace qdslam::transport
