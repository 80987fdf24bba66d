// Offline back-fill: poses for the frames that tracking did not pose live — those before the map
// was initialised and those while tracking was lost — found afterwards by localising each frame
// against the final map (relocalisation, then frame-to-frame tracking from the first success).
// Only offline runs can do this: it needs the whole recording and the finished map.
#pragma once

#include <cstddef>
#include <optional>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "core/map/map.hpp"
#include "core/pipeline/system_config.hpp"
#include "core/tracking/tracker.hpp"

namespace qdslam {

// One gap: consecutive frames without a live pose, in the order they are to be localised. A gap
// before the first live pose is localised backwards in time (from the frame next to the map's
// first keyframes outwards), a gap after a tracking loss forwards.
struct BackfillGap {
  std::vector<std::size_t> frames;  // frame indices, in processing order
};

// The gaps of a run: `posed[i]` says whether frame i has a live pose. A leading gap is reversed.
std::vector<BackfillGap> backfill_gaps(const std::vector<bool>& posed);

class Backfiller {
 public:
  // `map`: the final map (not null). Tracking runs in localisation-only mode with `config`'s
  // tracking parameters.
  Backfiller(const SystemConfig& config, const PinholeCamera& camera, MapSnapshotPtr map);

  // Starts a gap: the frames that follow are tracked one from the other until the next start.
  void start_gap();
  // The frame's camera pose (T_w_c) in the map, or nullopt when it could not be localised.
  // Frames of one gap must come in the gap's order. `mask`: the data set's field-of-view mask.
  std::optional<SE3d> localize(const cv::Mat& image, std::size_t frame_index, const cv::Mat& mask = {});

 private:
  TrackerConfig config_;  // tracking in localisation-only mode
  PinholeCamera camera_;
  MapSnapshotPtr map_;
  std::optional<Tracker> tracker_;
  double clock_ = 0.0;  // the tracker's timestamps: increasing in processing order (a gap may run backwards)
};

}  // namespace qdslam
