// The pipeline's outputs to OpenIGTLink clients: a PublishSink over IgtlServer.
#pragma once

#include <cstdio>

#include "server/integrations/igtl_server.hpp"
#include "server/pipeline/publish_sink.hpp"

namespace qdslam::server {

class IgtlSink final : public PublishSink {
 public:
  explicit IgtlSink(IgtlServer& server) : server_(server) {}
  void pose(const StampedPose& T_w_c) override { server_.publish_pose(T_w_c.timestamp, T_w_c.T_w_c); }
  void keyframes(double stamp, const Trajectory& keyframes) override { server_.publish_path(stamp, keyframes); }
  void sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    server_.publish_sparse_map(stamp, std::move(cloud));
  }
  void dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    server_.publish_dense_cloud(stamp, std::move(cloud));
  }
  void status(const transport::Status& s) override {
    char text[256];
    std::snprintf(text, sizeof text, "%s; %u keyframes, %llu sparse points, %llu dense points, %.1f fps%s",
                  s.tracking_reason.empty() ? "-" : s.tracking_reason.c_str(), s.keyframes,
                  static_cast<unsigned long long>(s.sparse_points), static_cast<unsigned long long>(s.dense_points),
                  s.fps, s.exploration_finished ? "; exploration finished" : "");
    server_.publish_state(s.stamp, s.tracking_state, text);
  }
  bool wants_frames() const override { return server_.wants_frames(); }
  void frame(double stamp, const cv::Mat& image, const std::vector<cv::Point2f>&) override {
    server_.publish_frame(stamp, image);
  }
  bool flush(std::chrono::milliseconds timeout) override { return server_.flush(timeout); }
  void add_stages(std::vector<transport::StageStatus>& stages) const override { stages.push_back(server_.status()); }

 private:
  IgtlServer& server_;
};

}  // namespace qdslam::server
