// Offline back-fill (see backfill.hpp).
#include "core/pipeline/backfill.hpp"

#include <algorithm>

#include "core/tracking/tracker.hpp"

namespace qdslam {

std::vector<BackfillGap> backfill_gaps(const std::vector<bool>& posed) {
  std::vector<BackfillGap> gaps;
  for (std::size_t i = 0; i < posed.size();) {
    if (posed[i]) {
      ++i;
      continue;
    }
    BackfillGap g;
    const std::size_t begin = i;
    while (i < posed.size() && !posed[i]) g.frames.push_back(i++);
    // Before the first live pose the nearest localised neighbour is the gap's end.
    if (begin == 0 && i < posed.size()) std::reverse(g.frames.begin(), g.frames.end());
    gaps.push_back(std::move(g));
  }
  return gaps;
}

Backfiller::Backfiller(const SystemConfig& config, const PinholeCamera& camera, MapSnapshotPtr map)
    : config_(tracker_config(config)), camera_(camera), map_(std::move(map)) {
  config_.tracking.localization_only = true;
}

void Backfiller::start_gap() {
  tracker_.emplace(config_, camera_);
  tracker_->use_loaded_map(map_);
}

std::optional<SE3d> Backfiller::localize(const cv::Mat& image, std::size_t frame_index, const cv::Mat& mask) {
  if (!tracker_) start_gap();
  clock_ += 1.0;
  const TrackingOutput out = tracker_->process(image, frame_index, clock_, map_, false, mask);
  if (out.T_w_c && out.map && out.map->map_id == map_->map_id) return out.T_w_c;
  // A tracker lost in a young map resets and would start a map of its own: back to ours.
  if (tracker_->state() == TrackingState::kNotInitialized || tracker_->state() == TrackingState::kInitializing)
    start_gap();
  return std::nullopt;
}

}  // namespace qdslam
