// What the server publishes of a map snapshot: the keyframe path and the sparse cloud. Built on
// the publish_map stage's thread, off the mapping thread.
#pragma once

#include <memory>

#include "core/geometry/point_cloud.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/map.hpp"

namespace qdslam::server {

struct SparseMapMessage {
  double stamp = 0.0;                 // the newest keyframe's timestamp
  Trajectory keyframes;               // keyframe poses (T_w_c) by timestamp
  std::shared_ptr<PointCloud> cloud;  // landmarks in id order, with normals; colours when any keyframe has them
};

// Each landmark is coloured from the first keyframe (in map order) that observes it: the colour
// kept per keypoint, else (a keyframe read from a map file) its colour image at the keypoint; a
// landmark no coloured keyframe observes is grey. Without any colour the cloud has none.
SparseMapMessage sparse_map_message(const MapSnapshot& map);

}  // namespace qdslam::server
