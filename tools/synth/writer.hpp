// Writes a generated sequence to disk: frames/*.png, depth/*.png, groundtruth.tum,
// calibration.yaml (OpenCV), camera_info.yaml (ROS), surface.ply and README.txt; with the
// clinical effects also masks/*.png and calibration_given.yaml / camera_info_given.yaml; with
// procedure events events.txt.
#pragma once

#include <opencv2/core.hpp>
#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/geometry/pose.hpp"
#include "tools/synth/scene.hpp"
#include "tools/synth/synth_config.hpp"
#include "tools/synth/texture.hpp"

namespace qdslam::synth {

// Depth PNG scale: stored value = z / kDepthUnitMm (0 = no surface).
inline constexpr double kDepthUnitMm = 0.01;

// "000042.png"
std::string frame_file_name(int index);

// z in mm (CV_32F, 0 = none) -> CV_16U in kDepthUnitMm; depths beyond the 16-bit range
// become 0 (no reading), as on real depth sensors.
cv::Mat depth_to_u16(const cv::Mat& depth_mm);

// The ground-truth mesh with albedo colours (sRGB) and the per-vertex "views" scalar.
TriangleMesh make_surface(const Scene& scene, const TissueTexture& texture, const std::vector<std::uint32_t>& views);

class SequenceWriter {
 public:
  // Creates DIR/frames (and DIR/depth, DIR/masks); throws IoError naming the directory on failure.
  SequenceWriter(const SynthConfig& config);

  void write_frame(int index, const cv::Mat& bgr) const;
  void write_depth(int index, const cv::Mat& depth_mm) const;
  void write_mask(int index, const cv::Mat& mask) const;
  void write_groundtruth(const Trajectory& poses) const;
  void write_calibration(const CameraIntrinsics& k) const;
  // The perturbed calibration a run should be handed (calibration_given.yaml, camera_info_given.yaml).
  void write_given_calibration(const CameraIntrinsics& k) const;
  void write_surface(const TriangleMesh& surface) const;
  // A text file in the sequence folder (events.txt).
  void write_text(const std::string& name, const std::string& text) const;
  // Everything a user of the sequence needs to know, including how it was made;
  // `clinical` (the clinical effects' section, empty without them) is appended.
  void write_readme(const CameraIntrinsics& k, const Scene& scene, double exposure, double smooth_fraction,
                    std::size_t seen_vertices, const std::string& clinical = "") const;

  std::string path(const std::string& name) const;

 private:
  void write_png(const std::string& file, const cv::Mat& image) const;
  SynthConfig config_;
};

}  // namespace qdslam::synth
