// The pipeline's outputs on DDS: a PublishSink over transport's SlamPublisher (its publish_* only
// fill latest-wins mailboxes, so tracking never waits for the network).
#pragma once

#include "server/pipeline/publish_sink.hpp"
#include "server/server_config.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server {

transport::DdsOptions dds_options(const TransportConfig& config);

class TransportSink final : public PublishSink {
 public:
  explicit TransportSink(transport::SlamPublisher& publisher) : publisher_(publisher) {}
  void pose(const StampedPose& T_w_c) override { publisher_.publish_pose(T_w_c); }
  void keyframes(double stamp, const Trajectory& keyframes) override { publisher_.publish_keyframes(stamp, keyframes); }
  void sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    publisher_.publish_sparse_map(stamp, std::move(cloud));
  }
  void dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    publisher_.publish_dense_cloud(stamp, std::move(cloud));
  }
  void status(const transport::Status& status) override { publisher_.publish_status(status); }
  bool flush(std::chrono::milliseconds timeout) override { return publisher_.wait_for_acknowledgments(timeout); }

 private:
  transport::SlamPublisher& publisher_;
};

}  // namespace qdslam::server
