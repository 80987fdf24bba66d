// Self-calibration: the camera's intrinsics estimated from a map built with approximate ones.
//
// A laparoscope's calibration is often known only roughly (a focal length off by a few percent,
// radial distortion not modelled at all), and monocular SLAM absorbs the error into a bent
// trajectory and a warped cloud. Bundle adjustment of the whole map with the intrinsics free
// recovers them when the views constrain them: the focal length needs rotation and depth
// variation across the sweep, k1 needs landmarks seen near the image border. A parameter the map
// does not constrain (forward motion, a short map) is left at its given value: each free
// parameter's marginal standard deviation at the solution decides.
//
// The estimate is biased towards the given calibration by the map it starts from (observations
// the wrong calibration made outliers were pruned), so a run re-estimates on a map rebuilt with
// the previous estimate until it settles (qdslam-run --refine-calibration, docs/slam.md).
#pragma once

#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"
#include "core/mapping/mapping_config.hpp"

namespace qdslam {

struct IntrinsicsEstimate {
  bool ok = false;  // false: nothing was estimated (message says why); intrinsics = the given ones
  std::string message;
  CameraIntrinsics intrinsics;  // the given ones with the refined parameters replaced
  // The parameters refined, then those asked for but left at the given value (`kept` says why:
  // the map does not constrain it, the estimate is implausible, or it agrees with the given value),
  // each with the estimate and standard deviation of the adjustment that decided.
  struct Parameter {
    std::string name;  // "focal", "cx", "cy", "k1", "k2"
    double given = 0, estimate = 0, sigma = 0;
    bool refined = false;
    std::string kept;  // empty when refined
  };
  std::vector<Parameter> parameters;
  int keyframes = 0, landmarks = 0, observations = 0;
  // RMS pixel reprojection error over the observations within the Huber threshold, before and after
  // the adjustment with the refined parameters (equal when none was refined).
  double initial_rms_px = 0, final_rms_px = 0;
  int solves = 0;  // bundle adjustments run (one more for each parameter set aside)
};

// Bundle adjustment of every keyframe with features and every landmark seen by two of them,
// with the configured intrinsics free (Huber loss on the sigma-normalised pixel residual, the first
// keyframe and the scale held). Parameters whose standard deviation exceeds their bound, whose
// estimate is implausible or within min_significance standard deviations of the given value are set
// back to the given value and the adjustment is run again without them. The map is not changed.
// Never throws on degenerate input: ok = false and a message.
IntrinsicsEstimate estimate_intrinsics(const Map& map, const PinholeCamera& camera,
                                       const SelfCalibrationConfig& config = {});

}  // namespace qdslam
