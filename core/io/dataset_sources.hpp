// Internal: the concrete offline frame sources behind open_dataset() and the helpers they share
// (image decoding, image-folder listing, masks, nominal frame rate). Not part of the public API.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/io/frame_source.hpp"

namespace qdslam::io_detail {

// Decodes one frame as 8-bit BGR (colour files) or 8-bit grey (grey files); 16-bit images are
// scaled to 8 bits and alpha is dropped. Throws IoError naming the file when it is missing,
// corrupt or of an unsupported kind; never returns an empty Mat.
cv::Mat read_frame_image(const std::string& path);

// Image files (png/jpg/jpeg/bmp/ppm/pgm) in `dir`, sorted by name, without mask images (any
// file whose name contains "mask").
std::vector<std::filesystem::path> list_images(const std::filesystem::path& dir);

// Reads a valid-pixel mask (any image; > 127 counts as valid) as 8-bit 0/255 and checks its
// size. Throws IoError naming the file.
cv::Mat read_mask(const std::string& path, cv::Size expected);

// 1 / median positive step of the timestamps, 0 when it cannot be told.
double nominal_fps(const std::vector<double>& timestamps);

// True when the whole file stem is a non-negative integer, e.g. "000012" or "00004584".
std::optional<long long> numeric_stem(const std::filesystem::path& p);

struct ImageEntry {
  std::string path;
  double timestamp = 0.0;
  std::optional<SE3d> T_w_c_gt;
};

// A sequence of image files with per-frame timestamps and optional ground truth; images are
// decoded lazily, one per next().
class ImageListSource final : public FrameSource {
 public:
  ImageListSource(std::string description, std::vector<ImageEntry> entries,
                  std::optional<CameraIntrinsics> calibration, double fps, cv::Mat mask = {});

  std::optional<Frame> next() override;
  bool skip() override;
  std::size_t size() const override { return entries_.size(); }
  std::string description() const override { return description_; }
  std::optional<CameraIntrinsics> calibration() const override { return calibration_; }
  double fps() const override { return fps_; }
  cv::Mat fov_mask() const override { return mask_; }

 private:
  std::string description_;
  std::vector<ImageEntry> entries_;
  std::optional<CameraIntrinsics> calibration_;
  double fps_ = 0.0;
  cv::Mat mask_;
  std::size_t next_ = 0;
  cv::Size frame_size_;  // of the first frame decoded; every later frame must match
};

// The KITTI image folder of `dir` (image_l, image_0 or image_2 with images), if any.
std::optional<std::filesystem::path> kitti_image_dir(const std::filesystem::path& dir);

std::unique_ptr<FrameSource> open_synth(const std::filesystem::path& dir);
std::unique_ptr<FrameSource> open_kitti(const std::filesystem::path& dir);
std::unique_ptr<FrameSource> open_tum_folder(const std::filesystem::path& dir);
std::unique_ptr<FrameSource> open_video(const std::string& path);

}  // namespace qdslam::io_detail
