// TUM-style image folders: images in DIR, DIR/rgb or DIR/frames; timestamps from rgb.txt, the
// ground-truth file or the frame rate; ground truth associated by time, by frame-number file
// names or by order; calibration and field-of-view mask files when present.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/calibration.hpp"
#include "core/io/dataset_sources.hpp"
#include "core/io/io_util.hpp"
#include "core/io/tum.hpp"

namespace qdslam::io_detail {

namespace fs = std::filesystem;

namespace {

constexpr double kMaxTimeDifference = 0.02;  // seconds, as TUM's associate.py

// "timestamp filename" lines (TUM RGB-D rgb.txt); file names are relative to `dir`.
std::vector<ImageEntry> read_rgb_txt(const fs::path& dir, const fs::path& list) {
  const std::string text = read_file(list.string());
  LineReader lines(text);
  std::string_view line;
  std::vector<ImageEntry> out;
  while (lines.next(line)) {
    const auto tok = split_ws(line);
    if (tok.empty() || tok[0].front() == '#') continue;
    const std::string where = list.string() + ": line " + std::to_string(lines.line_number());
    double t = 0;
    if (tok.size() != 2 || !parse_double(tok[0], t) || !std::isfinite(t))
      throw IoError(where + ": expected 'timestamp filename'");
    const fs::path image = dir / std::string(tok[1]);
    if (!is_file(image)) throw IoError(where + ": image " + image.string() + " does not exist");
    out.push_back({image.string(), t, std::nullopt});
  }
  if (out.empty()) throw IoError(list.string() + ": lists no images");
  return out;
}

// Nearest ground-truth pose in time, if within kMaxTimeDifference. `gt` sorted by time.
std::optional<SE3d> nearest_pose(const Trajectory& gt, double t) {
  const auto it = std::lower_bound(gt.begin(), gt.end(), t,
                                   [](const StampedPose& p, double v) { return p.timestamp < v; });
  const StampedPose* best = nullptr;
  if (it != gt.end()) best = &*it;
  if (it != gt.begin() && (!best || t - std::prev(it)->timestamp < best->timestamp - t)) best = &*std::prev(it);
  if (best && std::abs(best->timestamp - t) <= kMaxTimeDifference) return best->T_w_c;
  return std::nullopt;
}

std::optional<fs::path> first_file(const std::vector<fs::path>& dirs, const std::vector<const char*>& names) {
  for (const auto& d : dirs)
    for (const char* n : names)
      if (is_file(d / n)) return d / n;
  return std::nullopt;
}

}  // namespace

std::unique_ptr<FrameSource> open_tum_folder(const fs::path& dir) {
  fs::path image_dir;
  for (const fs::path& d : {dir / "rgb", dir / "frames", dir})
    if (!list_images(d).empty()) {
      image_dir = d;
      break;
    }
  const fs::path rgb_txt = dir / "rgb.txt";
  if (image_dir.empty() && !is_file(rgb_txt))
    throw IoError(dir.string() + ": no images (png/jpg/jpeg/bmp/ppm/pgm) in it, in rgb/ or in frames/");
  std::vector<fs::path> search_dirs{dir};
  if (!image_dir.empty() && image_dir != dir) search_dirs.push_back(image_dir);

  std::vector<ImageEntry> entries;
  const bool timed = is_file(rgb_txt);
  if (timed) {
    entries = read_rgb_txt(dir, rgb_txt);
  } else {
    const auto images = list_images(image_dir);
    for (std::size_t i = 0; i < images.size(); ++i)
      entries.push_back({images[i].string(), static_cast<double>(i) / kDefaultFrameRate, std::nullopt});
  }

  std::string gt_note = "no ground truth";
  const auto gt_path = first_file(search_dirs, {"groundtruth.tum", "groundtruth.txt", "poses_tum_format.txt"});
  double fps = timed ? nominal_fps([&] {
    std::vector<double> t;
    for (const auto& e : entries) t.push_back(e.timestamp);
    return t;
  }())
                     : kDefaultFrameRate;
  if (gt_path) {
    Trajectory gt = read_tum(gt_path->string());
    std::size_t matched = 0;
    if (timed) {
      std::sort(gt.begin(), gt.end(), [](const auto& a, const auto& b) { return a.timestamp < b.timestamp; });
      for (auto& e : entries)
        if ((e.T_w_c_gt = nearest_pose(gt, e.timestamp))) ++matched;
      gt_note = "ground truth by time";
    } else {
      // Frame-number file names (e.g. 00004584.jpg <-> "4584 tx ...") are the strongest link:
      // they survive missing frames or poses. Their numbers then are the frames' timestamps, so
      // estimated and true trajectories share one time axis.
      bool stems = !entries.empty();
      for (const auto& e : entries) stems = stems && numeric_stem(e.path).has_value();
      if (stems) {
        for (auto& e : entries) {
          const auto s = static_cast<double>(*numeric_stem(e.path));
          for (const auto& p : gt)
            if (std::abs(p.timestamp - s) < 1e-6) {
              e.T_w_c_gt = p.T_w_c;
              ++matched;
              break;
            }
        }
      }
      if (matched > 0) {
        for (auto& e : entries) e.timestamp = static_cast<double>(*numeric_stem(e.path));
        fps = 0.0;  // frame numbers, not seconds: the rate is unknown
        gt_note = "ground truth by frame number";
      } else if (gt.size() == entries.size()) {
        for (std::size_t i = 0; i < entries.size(); ++i) {
          entries[i].timestamp = gt[i].timestamp;
          entries[i].T_w_c_gt = gt[i].T_w_c;
        }
        matched = entries.size();
        std::vector<double> t;
        for (const auto& e : entries) t.push_back(e.timestamp);
        fps = nominal_fps(t);
        gt_note = "ground truth by order";
      } else {
        log().warn("{}: {} poses for {} images and no rgb.txt or frame-number names to associate them; "
                   "ground truth ignored", gt_path->string(), gt.size(), entries.size());
      }
    }
    if (matched > 0 && matched < entries.size())
      log().warn("{}: ground truth for {} of {} frames", gt_path->string(), matched, entries.size());
    if (matched > 0) gt_note += " (" + gt_path->filename().string() + ", " + std::to_string(matched) + " frames)";
  }

  const cv::Size size = read_frame_image(entries.front().path).size();
  std::optional<CameraIntrinsics> k;
  if (const auto yaml = first_file(search_dirs, {"calibration.yaml", "camera_info.yaml"})) {
    k = read_calibration(yaml->string());
  } else if (const auto txt = first_file(search_dirs, {"camera_intrinsics_per_view"})) {
    k = read_fxfycxcy(txt->string(), size.width, size.height);
  }
  cv::Mat mask;
  if (const auto m = first_file(search_dirs, {"undistorted_mask.bmp", "mask.png", "undistorted_mask.png", "mask.bmp"}))
    mask = read_mask(m->string(), size);

  const std::string desc = "image folder " + (image_dir.empty() ? dir : image_dir).string() + " (" +
                           std::to_string(entries.size()) + " frames, " + gt_note + (k ? ", calibrated" : "") +
                           (mask.empty() ? "" : ", mask") + ")";
  return std::make_unique<ImageListSource>(desc, std::move(entries), k, fps, mask);
}

}  // namespace qdslam::io_detail
