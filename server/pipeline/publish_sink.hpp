// Where the pipeline's outputs go. The server plugs in the DDS publisher (transport_sink.hpp);
// the unit tests plug in a recorder, so that the stage graph, the queue policies and the commands
// are tested without a network. Every method may be called from any pipeline thread and must not
// block on a consumer (SlamPublisher's publish_* only post to its topics' stages).
#pragma once

#include <memory>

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
  // Waits until what was published reached the matched subscribers (before the process exits);
  // false on timeout. Sinks without delivery guarantees return true.
  virtual bool flush(std::chrono::milliseconds /*timeout*/) { return true; }
};

}  // namespace qdslam::server
