// Where the pipeline's outputs go. The server plugs in the DDS publisher (transport_sink.hpp);
// the unit tests plug in a recorder, so that the stage graph, the queue policies and the commands
// are tested without a network. Every method may be called from any pipeline thread and must not
// block on a consumer (SlamPublisher's publish_* only post to its topics' stages).
#pragma once

#include <chrono>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "transport/slam_topics.hpp"

namespace qdslam::server {

class PublishSink {
 public:
  virtual ~PublishSink() = default;
  virtual void pose(const StampedPose& T_w_c) = 0;
  virtual void keyframes(double stamp, const Trajectory& keyframes) = 0;
  virtual void sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) = 0;
  virtual void dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) = 0;
  virtual void status(const transport::Status& status) = 0;
  // Tracked frames (the decoded image, shared: not to be written to) and where the tracked
  // landmarks' features are in it (empty when not tracked), for sinks that show them; the
  // pipeline calls frame() only when wants_frames() is true.
  virtual bool wants_frames() const { return false; }
  virtual void frame(double /*stamp*/, const cv::Mat& /*image*/, const std::vector<cv::Point2f>& /*features*/) {}
  // Rows of the sink's own stages for the status topic (the OpenIGTLink endpoint has one).
  virtual void add_stages(std::vector<transport::StageStatus>& /*stages*/) const {}
  // Waits until what was published reached the matched subscribers (before the process exits);
  // false on timeout. Sinks without delivery guarantees return true.
  virtual bool flush(std::chrono::milliseconds /*timeout*/) { return true; }
};

// Hands every output to each of several sinks in turn (DDS and OpenIGTLink, say).
class FanOutSink final : public PublishSink {
 public:
  explicit FanOutSink(std::vector<PublishSink*> sinks) : sinks_(std::move(sinks)) {}
  void pose(const StampedPose& T_w_c) override {
    for (auto* s : sinks_) s->pose(T_w_c);
  }
  void keyframes(double stamp, const Trajectory& keyframes) override {
    for (auto* s : sinks_) s->keyframes(stamp, keyframes);
  }
  void sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    for (auto* s : sinks_) s->sparse_map(stamp, cloud);
  }
  void dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) override {
    for (auto* s : sinks_) s->dense_cloud(stamp, cloud);
  }
  void status(const transport::Status& status) override {
    for (auto* s : sinks_) s->status(status);
  }
  bool wants_frames() const override {
    for (auto* s : sinks_)
      if (s->wants_frames()) return true;
    return false;
  }
  void frame(double stamp, const cv::Mat& image, const std::vector<cv::Point2f>& features) override {
    for (auto* s : sinks_)
      if (s->wants_frames()) s->frame(stamp, image, features);
  }
  void add_stages(std::vector<transport::StageStatus>& stages) const override {
    for (auto* s : sinks_) s->add_stages(stages);
  }
  bool flush(std::chrono::milliseconds timeout) override {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    bool ok = true;
    for (auto* s : sinks_) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      ok = s->flush(std::max(left, std::chrono::milliseconds(0))) && ok;
    }
    return ok;
  }

 private:
  std::vector<PublishSink*> sinks_;
};

}  // namespace qdslam::server
