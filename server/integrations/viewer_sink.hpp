// The pipeline's outputs to the browser view: a PublishSink over ViewerServer.
#pragma once

#include "server/integrations/viewer/viewer_server.hpp"
#include "server/pipeline/publish_sink.hpp"

namespace qdslam::server {

class ViewerSink final : public PublishSink {
 public:
  explicit ViewerSink(ViewerServer& server) : server_(server) {}
  void pose(const StampedPose& T_w_c) override { server_.publish_pose(T_w_c.timestamp, T_w_c.T_w_c); }
  void keyframes(double stamp, const Trajectory& keyframes) override { server_.publish_path(stamp, keyframes); }
  void sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    server_.publish_sparse_map(stamp, std::move(cloud));
  }
  void dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    server_.publish_dense_cloud(stamp, std::move(cloud));
  }
  void status(const transport::Status& s) override { server_.publish_status(s); }
  bool wants_frames() const override { return server_.wants_frames(); }
  void frame(double stamp, const cv::Mat& image, const std::vector<cv::Point2f>& features) override {
    server_.publish_frame(stamp, image, features);
  }
  bool flush(std::chrono::milliseconds timeout) override { return server_.flush(timeout); }
  void add_stages(std::vector<transport::StageStatus>& stages) const override { stages.push_back(server_.status()); }

 private:
  ViewerServer& server_;
};

}  // namespace qdslam::server
