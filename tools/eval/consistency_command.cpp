// qdslam-eval consistency: the held-out-view check of a cloud (core/dense/held_out.hpp) from the
// files a run leaves, for recordings without ground truth. The keyframes' own depth maps are not
// stored in the map file, so they are computed again: every pair of the map's neighbourhood graph
// is densified and fused with the run's densification settings (`--config`; what qdslam-densify
// map does, without post-processing), and the given cloud is checked against those depth maps.
// With the run's settings the depth maps are the run's (batch densification is deterministic).
// `--masks` (instrument masks, e.g. the clinical preset's) also counts the points that lie on an
// instrument in the keyframe that created them: instrument pixels should leave no measured point.
// Those the hole filling interpolated (the cloud's `interpolated` field) are counted apart: where
// an instrument covers a region that tissue encloses, the filling spans it with the tissue's
// surface, a guess at what lies behind the instrument, not a point on it.
#include <cmath>
#include <iomanip>
#include <iostream>
#include <map>
#include <span>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/io/image_files.hpp"
#include "core/map/map_file.hpp"
#include "core/pipeline/dense_stage.hpp"
#include "core/pipeline/system_config.hpp"
#include "tools/common/densify_json.hpp"

namespace qdslam {
namespace {

struct InstrumentPoints {
  std::size_t checked = 0;        // points with a creator keyframe whose mask was read
  std::size_t on_instrument = 0;  // of those, points on an instrument pixel of that keyframe's frame
  std::size_t interpolated = 0;   // of those on an instrument, points the hole filling interpolated
};

// Each point is projected into the keyframe that created it and looked up in the mask of that
// keyframe's frame (run_consistency has checked that the folder has a mask for every keyframe).
InstrumentPoints instrument_points(const PointCloud& cloud, std::span<const KeyframeId> creators,
                                   const MapSnapshot& map, const PinholeCamera& camera,
                                   const std::vector<std::filesystem::path>& files) {
  std::map<KeyframeId, std::vector<std::size_t>> by_keyframe;
  for (std::size_t i = 0; i < cloud.size(); ++i)
    if (creators[i] != kNoId) by_keyframe[creators[i]].push_back(i);
  InstrumentPoints r;
  const ScalarField* interpolated = cloud.scalar("interpolated");
  for (const auto& [id, points] : by_keyframe) {
    const MapSnapshot::KeyframeView* kf = map.keyframe(id);
    if (!kf || !kf->frame) continue;
    const cv::Mat mask =
        read_mask_image(files[kf->frame->frame_index].string(), cv::Size(camera.width(), camera.height()));
    const SE3d T_c_w = kf->T_w_c.inverse();
    for (std::size_t i : points) {
      ++r.checked;
      const auto px = camera.project(T_c_w * cloud.points[i].cast<double>());
      if (!px || !camera.in_image(*px)) continue;
      if (mask.at<std::uint8_t>(static_cast<int>(std::lround(px->y())), static_cast<int>(std::lround(px->x()))) != 0) {
        ++r.on_instrument;
        if (interpolated && interpolated->values[i] > 0.0f) ++r.interpolated;
      }
    }
  }
  return r;
}

}  // namespace

std::vector<std::filesystem::path> mask_files(const std::string& dir) {
  auto files = list_image_files(dir);
  if (files.empty()) throw InputError("--masks '" + dir + "': no mask images in it");
  return files;
}

void run_consistency(const ConsistencyCommand& c) {
  SystemConfig config = c.config.empty() ? SystemConfig{} : load_system_config(c.config);
  config.densify.enabled = true;
  config.postprocess.outlier_filter = "none";  // only the depth maps are needed
  config.postprocess.denoiser = "none";
  const PointCloud cloud = load_cloud(c.cloud);
  // What can be told from the inputs alone is told before the depth maps are computed.
  const std::vector<KeyframeId> creators = point_creators(cloud);
  const std::vector<std::filesystem::path> masks =
      c.masks.empty() ? std::vector<std::filesystem::path>{} : mask_files(c.masks);
  const LoadedMap loaded = load_map(c.map);
  const MapSnapshotPtr snapshot = loaded.map->snapshot();
  bool images = false;
  std::size_t last_frame = 0;
  for (const auto& [id, kf] : snapshot->keyframes) {
    images = images || (kf.frame && !kf.frame->gray.empty());
    if (kf.frame) last_frame = std::max(last_frame, kf.frame->frame_index);
  }
  if (!masks.empty() && last_frame >= masks.size())
    throw InputError("--masks '" + c.masks + "': the map has a keyframe of frame " + std::to_string(last_frame) +
                     " but the folder has " + std::to_string(masks.size()) + " masks (one per frame, in frame order)");
  if (!images)
    throw InputError("map '" + c.map + "': its keyframes carry no images (saved by a run with densification off, " +
                     "--no-dense): the check needs the keyframes' images to compute their depth maps");
  std::cerr << "qdslam-eval consistency: " << snapshot->keyframes.size()
            << " keyframes; computing their depth maps (densifying the map's keyframe pairs) ...\n";
  DenseStage stage({config.densify, config.postprocess}, PinholeCamera(loaded.camera));
  DenseStageReport densified;
  stage.finish(snapshot, &densified);
  const HeldOutReport r = stage.held_out_check(cloud, c.tolerance);

  std::cout << "held-out-view check of " << c.cloud << " (" << cloud.size() << " points) against " << r.keyframes.size()
            << " keyframes of " << c.map << " (" << densified.densify.pairs_done << " pairs densified)\n";
  std::cout << std::fixed << std::setprecision(1) << "  agreeing within " << r.tolerance * 100.0
            << " % of depth: " << r.agreeing_fraction * 100.0 << " % of " << r.compared << " compared pixels\n"
            << std::setprecision(3) << "  median relative difference: " << r.median_relative * 100.0 << " %\n"
            << std::setprecision(1) << "  field of view covered: " << r.coverage * 100.0 << " %\n";
  if (c.per_keyframe) {
    std::cout << "  keyframe  compared  agreeing %  median %  coverage %\n";
    for (const HeldOutKeyframe& k : r.keyframes)
      std::cout << "  " << std::setw(8) << k.id << std::setw(10) << k.compared << std::setw(12) << std::setprecision(1)
                << 100.0 * k.agreeing_fraction() << std::setw(10) << std::setprecision(3) << k.median_relative * 100.0
                << std::setw(12) << std::setprecision(1) << 100.0 * k.coverage() << "\n";
  }
  if (r.compared == 0)
    std::cerr << "qdslam-eval consistency: no pixel could be compared (does the cloud belong to this map? its "
                 "'keyframe' ids must be the map's)\n";
  nlohmann::json j = tools::held_out_json(r);
  if (!c.masks.empty()) {
    const InstrumentPoints ip = instrument_points(cloud, creators, *snapshot, PinholeCamera(loaded.camera), masks);
    const double share = ip.checked ? static_cast<double>(ip.on_instrument) / static_cast<double>(ip.checked) : 0.0;
    std::cout << "  on an instrument (" << c.masks << "): " << ip.on_instrument << " of " << ip.checked << " points ("
              << std::setprecision(3) << share * 100.0 << " %), in the keyframe that created them; "
              << ip.on_instrument - ip.interpolated << " measured, " << ip.interpolated
              << " interpolated by the hole filling\n";
    j["instrument_points"] = ip.on_instrument;
    j["instrument_points_measured"] = ip.on_instrument - ip.interpolated;
    j["instrument_points_interpolated"] = ip.interpolated;
    j["instrument_points_checked"] = ip.checked;
    j["instrument_fraction"] = share;
  }
  if (!c.json.empty()) write_json_file(c.json, j);
}

}  // namespace qdslam
