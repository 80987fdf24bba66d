// open_dataset(): format names and the detection of a data set's layout from what is on disk.
#include <string>

#include "core/base/error.hpp"
#include "core/io/dataset_sources.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/io_util.hpp"

namespace qdslam {

DatasetFormat parse_dataset_format(const std::string& name) {
  const std::string n = io_detail::to_lower(name);
  if (n == "auto") return DatasetFormat::kAuto;
  if (n == "synth") return DatasetFormat::kSynth;
  if (n == "tum") return DatasetFormat::kTum;
  if (n == "kitti") return DatasetFormat::kKitti;
  if (n == "video") return DatasetFormat::kVideo;
  throw ConfigError("dataset format '" + name + "' is not known; allowed: auto, synth, tum, kitti, video");
}

std::size_t skip_frames(FrameSource& source, std::size_t count) {
  std::size_t skipped = 0;
  while (skipped < count && source.skip()) ++skipped;
  return skipped;
}

std::unique_ptr<FrameSource> open_dataset(const std::string& path, DatasetFormat format) {
  namespace fs = std::filesystem;
  const fs::path p(path);
  std::error_code ec;
  if (!fs::exists(p, ec)) throw IoError(path + ": data set path does not exist");
  const bool dir = io_detail::is_dir(p);
  if (format == DatasetFormat::kVideo || (format == DatasetFormat::kAuto && !dir)) {
    if (dir) throw IoError(path + ": is a directory, not a video file");
    return io_detail::open_video(path);
  }
  if (!dir) throw IoError(path + ": is a file; image data sets are directories");
  switch (format) {
    case DatasetFormat::kSynth: return io_detail::open_synth(p);
    case DatasetFormat::kKitti: return io_detail::open_kitti(p);
    case DatasetFormat::kTum: return io_detail::open_tum_folder(p);
    default: break;
  }
  if (io_detail::is_dir(p / "frames") && io_detail::is_file(p / "groundtruth.tum")) return io_detail::open_synth(p);
  if (io_detail::kitti_image_dir(p) && (io_detail::is_file(p / "poses.txt") || io_detail::is_file(p / "calib.txt")))
    return io_detail::open_kitti(p);
  return io_detail::open_tum_folder(p);
}

}  // namespace qdslam
