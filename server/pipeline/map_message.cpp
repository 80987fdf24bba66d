// sparse_map_message (see map_message.hpp).
#include "server/pipeline/map_message.hpp"

#include <algorithm>
#include <unordered_map>

namespace qdslam::server {

SparseMapMessage sparse_map_message(const MapSnapshot& map) {
  Trajectory keyframes;
  double stamp = 0.0;
  for (KeyframeId id : map.keyframe_order) {
    const auto* kf = map.keyframe(id);
    keyframes.push_back({kf->frame->timestamp, kf->T_w_c});
    stamp = std::max(stamp, kf->frame->timestamp);
  }
  std::sort(keyframes.begin(), keyframes.end(), [](const auto& a, const auto& b) { return a.timestamp < b.timestamp; });

  auto cloud = std::make_shared<PointCloud>();
  std::vector<LandmarkId> ids;
  ids.reserve(map.landmarks.size());
  for (const auto& [id, lm] : map.landmarks) ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  std::unordered_map<LandmarkId, Rgb> colour;
  for (KeyframeId kid : map.keyframe_order) {
    const auto* kf = map.keyframe(kid);
    // The colours kept per keypoint, else (a keyframe read from a map file) its colour image.
    const auto& kc = kf->frame->keypoint_colors;
    const cv::Mat& c = kf->frame->color;
    if (kc.empty() && (c.empty() || c.type() != CV_8UC3)) continue;
    for (std::size_t k = 0; k < kf->landmarks.size() && k < kf->frame->keypoints.size(); ++k) {
      if (kf->landmarks[k] == kNoId || colour.count(kf->landmarks[k])) continue;
      cv::Vec3b bgr;
      if (k < kc.size()) {
        bgr = kc[k];
      } else {
        const cv::Point pt(cvRound(kf->frame->keypoints[k].pt.x), cvRound(kf->frame->keypoints[k].pt.y));
        if (c.empty() || pt.x < 0 || pt.y < 0 || pt.x >= c.cols || pt.y >= c.rows) continue;
        bgr = c.at<cv::Vec3b>(pt);
      }
      colour[kf->landmarks[k]] = Rgb{bgr[2], bgr[1], bgr[0]};
    }
  }
  const bool coloured = !colour.empty();
  for (LandmarkId id : ids) {
    const auto& lm = map.landmarks.at(id);
    cloud->points.push_back(lm.p_w.cast<float>());
    cloud->normals.push_back(lm.normal.cast<float>());
    if (coloured) {
      const auto it = colour.find(id);
      cloud->colors.push_back(it == colour.end() ? Rgb{128, 128, 128} : it->second);
    }
  }
  return {stamp, std::move(keyframes), std::move(cloud)};
}

}  // namespace qdslam::server
