// The image-file frame source and the synthetic-generator and KITTI layouts built on it.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/calibration.hpp"
#include "core/io/dataset_sources.hpp"
#include "core/io/image_files.hpp"
#include "core/io/io_util.hpp"
#include "core/io/png_decode.hpp"
#include "core/io/tum.hpp"

namespace qdslam::io_detail {

namespace fs = std::filesystem;

cv::Mat read_frame_image(const std::string& path) {
  cv::Mat img;
  try {
    // PNG frames (the generator's, most recordings' exports) through the fast path, the rest and
    // the PNG variants it leaves out through OpenCV: the same image either way.
    if (to_lower(fs::path(path).extension().string()) == ".png") {
      // A missing file is named below, as for the other formats.
      std::string bytes = is_file(path) ? read_file(path) : std::string();
      if (!bytes.empty()) {
        const cv::Mat data(1, static_cast<int>(bytes.size()), CV_8UC1, bytes.data());  // the bytes, not copied
        img = decode_png({data.ptr<std::uint8_t>(), bytes.size()}, path);
        if (img.empty()) img = cv::imdecode(data, cv::IMREAD_UNCHANGED);
      }
    } else {
      img = cv::imread(path, cv::IMREAD_UNCHANGED);
    }
  } catch (const cv::Exception& e) {
    throw IoError(path + ": cannot decode image: " + e.what());
  }
  if (img.empty()) {
    if (!is_file(path)) throw IoError(path + ": image file does not exist");
    throw IoError(path + ": cannot read image (unreadable, corrupt or not an image)");
  }
  if (img.depth() == CV_16U) {
    cv::Mat eight;
    img.convertTo(eight, CV_8U, 1.0 / 256.0);
    img = eight;
  } else if (img.depth() != CV_8U) {
    throw IoError(path + ": unsupported image depth (only 8- and 16-bit images are frames)");
  }
  if (img.channels() == 4) {
    cv::Mat bgr;
    cv::cvtColor(img, bgr, cv::COLOR_BGRA2BGR);
    img = bgr;
  } else if (img.channels() != 1 && img.channels() != 3) {
    throw IoError(path + ": unsupported image with " + std::to_string(img.channels()) + " channels");
  }
  return img;
}

std::vector<fs::path> list_images(const fs::path& dir) {
  auto files = list_files(dir, {".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm"});
  std::erase_if(files, [](const fs::path& p) { return to_lower(p.filename().string()).find("mask") != std::string::npos; });
  return files;
}

cv::Mat read_mask(const std::string& path, cv::Size expected) {
  cv::Mat m;
  try {
    m = cv::imread(path, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    throw IoError(path + ": cannot decode mask image: " + e.what());
  }
  if (m.empty()) throw IoError(path + ": cannot read mask image (unreadable or corrupt)");
  if (m.size() != expected)
    throw IoError(path + ": mask is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) + " but the frames are " +
                  std::to_string(expected.width) + "x" + std::to_string(expected.height));
  cv::Mat bin;
  cv::threshold(m, bin, 127, 255, cv::THRESH_BINARY);
  return bin;
}

double nominal_fps(const std::vector<double>& t) {
  std::vector<double> dt;
  for (std::size_t i = 1; i < t.size(); ++i)
    if (t[i] > t[i - 1]) dt.push_back(t[i] - t[i - 1]);
  if (dt.empty()) return 0.0;
  std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2), dt.end());
  return 1.0 / dt[dt.size() / 2];
}

std::optional<long long> numeric_stem(const fs::path& p) {
  const std::string stem = p.stem().string();
  if (stem.empty() || stem.size() > 18 || !std::all_of(stem.begin(), stem.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::nullopt;
  return std::stoll(stem);
}

ImageListSource::ImageListSource(std::string description, std::vector<ImageEntry> entries,
                                 std::optional<CameraIntrinsics> calibration, double fps, cv::Mat mask)
    : description_(std::move(description)), entries_(std::move(entries)), calibration_(std::move(calibration)),
      fps_(fps), mask_(std::move(mask)) {}

std::optional<Frame> ImageListSource::next() {
  if (next_ >= entries_.size()) return std::nullopt;
  const ImageEntry& e = entries_[next_];
  Frame f;
  f.index = next_;
  f.timestamp = e.timestamp;
  f.image = read_frame_image(e.path);
  f.T_w_c_gt = e.T_w_c_gt;
  f.name = fs::path(e.path).filename().string();
  if (frame_size_.empty()) {
    frame_size_ = f.image.size();
  } else if (f.image.size() != frame_size_) {
    throw IoError(e.path + ": image is " + std::to_string(f.image.cols) + "x" + std::to_string(f.image.rows) +
                  " but the sequence started at " + std::to_string(frame_size_.width) + "x" +
                  std::to_string(frame_size_.height));
  }
  ++next_;
  return f;
}

bool ImageListSource::skip() {
  if (next_ >= entries_.size()) return false;
  ++next_;
  return true;
}

std::optional<fs::path> kitti_image_dir(const fs::path& dir) {
  for (const char* name : {"image_l", "image_0", "image_2"})
    if (!list_images(dir / name).empty()) return dir / name;
  return std::nullopt;
}

std::unique_ptr<FrameSource> open_synth(const fs::path& dir) {
  const fs::path frames_dir = dir / "frames";
  const fs::path gt_path = dir / "groundtruth.tum";
  auto images = list_images(frames_dir);
  std::erase_if(images, [](const fs::path& p) { return to_lower(p.extension().string()) != ".png"; });
  if (images.empty()) throw IoError(frames_dir.string() + ": no PNG frames (synthetic layout expects frames/*.png)");
  if (!is_file(gt_path)) throw IoError(gt_path.string() + ": missing (synthetic layout expects groundtruth.tum)");
  const Trajectory gt = read_tum(gt_path.string());
  if (gt.size() != images.size())
    throw IoError(dir.string() + ": " + std::to_string(images.size()) + " frames in frames/ but " +
                  std::to_string(gt.size()) + " poses in groundtruth.tum (one pose per frame expected)");
  std::vector<ImageEntry> entries;
  std::vector<double> times;
  for (std::size_t i = 0; i < images.size(); ++i) {
    entries.push_back({images[i].string(), gt[i].timestamp, gt[i].T_w_c});
    times.push_back(gt[i].timestamp);
  }
  std::optional<CameraIntrinsics> k;
  if (is_file(dir / "calibration.yaml")) k = read_calibration((dir / "calibration.yaml").string());
  else log().warn("{}: no calibration.yaml in the synthetic data set", dir.string());
  cv::Mat mask;
  if (is_file(dir / "mask.png")) mask = read_mask((dir / "mask.png").string(), read_frame_image(images[0].string()).size());
  const std::string desc = "synthetic sequence " + dir.string() + " (" + std::to_string(entries.size()) + " frames)";
  return std::make_unique<ImageListSource>(desc, std::move(entries), k, nominal_fps(times), mask);
}

std::unique_ptr<FrameSource> open_kitti(const fs::path& dir) {
  const auto image_dir = kitti_image_dir(dir);
  if (!image_dir) throw IoError(dir.string() + ": no KITTI image folder (image_l, image_0 or image_2 with images)");
  const auto images = list_images(*image_dir);

  std::vector<double> times;
  const fs::path times_path = dir / "times.txt";
  if (is_file(times_path)) {
    const std::string text = read_file(times_path.string());
    LineReader lines(text);
    std::string_view line;
    while (lines.next(line)) {
      const auto tok = split_ws(line);
      if (tok.empty()) continue;
      double t = 0;
      if (tok.size() != 1 || !parse_double(tok[0], t) || !std::isfinite(t))
        throw IoError(times_path.string() + ": line " + std::to_string(lines.line_number()) + ": expected one timestamp");
      times.push_back(t);
    }
  }
  Trajectory poses;
  const fs::path poses_path = dir / "poses.txt";
  if (is_file(poses_path)) poses = read_kitti_poses(poses_path.string());

  // KITTI names frames by their index in the full sequence, so a snippet (or a subsampled copy)
  // still finds its own pose row and time; otherwise fall back to the order of the files.
  const bool by_stem = std::all_of(images.begin(), images.end(), [&](const fs::path& p) {
    const auto s = numeric_stem(p);
    return s && (poses.empty() || static_cast<std::size_t>(*s) < poses.size()) &&
           (times.empty() || static_cast<std::size_t>(*s) < times.size());
  });
  if (!by_stem) {
    if (!poses.empty() && poses.size() != images.size())
      throw IoError(poses_path.string() + ": " + std::to_string(poses.size()) + " poses but " +
                    std::to_string(images.size()) + " images in " + image_dir->string());
    if (!times.empty() && times.size() != images.size())
      throw IoError(times_path.string() + ": " + std::to_string(times.size()) + " timestamps but " +
                    std::to_string(images.size()) + " images in " + image_dir->string());
  }
  std::vector<ImageEntry> entries;
  for (std::size_t i = 0; i < images.size(); ++i) {
    const std::size_t row = by_stem ? static_cast<std::size_t>(*numeric_stem(images[i])) : i;
    ImageEntry e{images[i].string(), times.empty() ? static_cast<double>(row) / 10.0 : times[row], std::nullopt};
    if (!poses.empty()) e.T_w_c_gt = poses[row].T_w_c;
    entries.push_back(std::move(e));
  }
  std::optional<CameraIntrinsics> k;
  const fs::path calib = dir / "calib.txt";
  if (is_file(calib)) {
    const cv::Mat first = read_frame_image(images[0].string());
    k = read_kitti_calibration(calib.string(), first.cols, first.rows);
  }
  std::vector<double> ts;
  for (const auto& e : entries) ts.push_back(e.timestamp);
  const std::string desc = "KITTI sequence " + dir.string() + " (" + std::to_string(entries.size()) + " frames" +
                           (poses.empty() ? "" : ", ground truth") + ")";
  return std::make_unique<ImageListSource>(desc, std::move(entries), k, nominal_fps(ts));
}

}  // namespace qdslam::io_detail

namespace qdslam {

std::vector<std::filesystem::path> list_image_files(const std::filesystem::path& dir) {
  return io_detail::list_images(dir);
}

cv::Mat read_mask_image(const std::string& path, cv::Size expected) { return io_detail::read_mask(path, expected); }

}  // namespace qdslam
