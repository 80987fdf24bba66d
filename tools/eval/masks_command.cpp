// qdslam-eval masks: how much of the instruments the pre-processing's instrument mask covers, and
// how much tissue it takes, against a data set's true per-frame masks (qdslam-synth --clinical's
// masks/ folder, or any folder of one mask image per frame in frame order). Both of the
// pre-processor's masks are scored: the strict one (features and densification) and the one the
// hysteresis grows over thin tips (densification only; PreprocessConfig::instrument_grow_saturation).
// Without true masks (real recordings) it reports how much of each frame the masks take.
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/eval/mask_eval.hpp"
#include "core/image/preprocess.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/image_files.hpp"
#include "core/pipeline/system_config.hpp"

namespace qdslam {
namespace {

nlohmann::json score_json(const MaskScore& s, bool with_truth) {
  nlohmann::json j{{"masked_fraction", s.predicted_fraction()}, {"masked_pixels", s.predicted}};
  if (with_truth) {
    j["recall"] = s.recall();
    j["beyond_margin_fraction"] = s.beyond_fraction();
    j["beyond_margin_pixels"] = s.beyond;
  }
  return j;
}

std::string percent(double f, int digits = 2) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(digits) << 100.0 * f << " %";
  return o.str();
}

}  // namespace

void run_masks(const MasksCommand& c) {
  const SystemConfig config = c.config.empty() ? SystemConfig{} : load_system_config(c.config);
  const PreprocessConfig& pc = config.preprocess;
  auto source = open_dataset(c.dataset);
  std::vector<std::filesystem::path> truth_files;
  const std::string truth_dir = c.masks.empty() ? (std::filesystem::path(c.dataset) / "masks").string() : c.masks;
  if (!c.masks.empty() || std::filesystem::is_directory(truth_dir)) {
    truth_files = mask_files(truth_dir);
  }
  const bool with_truth = !truth_files.empty();
  MaskScore strict_total, grown_total;
  std::size_t grey_frames = 0, frames_with_truth = 0;
  nlohmann::json per_frame = nlohmann::json::array();
  const std::size_t total = source->size();
  while (auto f = source->next()) {
    if (f->index % static_cast<std::size_t>(c.every) != 0) continue;
    if (with_truth && f->index >= truth_files.size())
      throw InputError("--masks '" + truth_dir + "' has " + std::to_string(truth_files.size()) +
                       " masks, the data set has a frame " + std::to_string(f->index) +
                       " (one mask per frame, in frame order)");
    const cv::Mat truth = with_truth ? read_mask_image(truth_files[f->index].string(), f->image.size())
                                     : cv::Mat(f->image.size(), CV_8UC1, cv::Scalar(0));
    InstrumentMasks m;
    if (f->image.channels() == 3 && pc.instrument_mask) {
      m = instrument_masks(f->image, pc.instrument_max_saturation, pc.instrument_min_area, pc.instrument_dilation_px,
                           pc.instrument_grow_saturation);
    } else if (f->image.channels() != 3) {
      ++grey_frames;  // no saturation: no instrument mask
    }
    const MaskScore strict = score_mask(m.strict, truth, c.margin_px);
    const MaskScore grown = score_mask(m.strict.empty() ? cv::Mat() : m.grown(), truth, c.margin_px);
    strict_total += strict;
    grown_total += grown;
    if (strict.truth > 0) ++frames_with_truth;
    if (c.per_frame)
      std::cout << "  frame " << f->index << ": strict " << percent(strict.predicted_fraction()) << " masked"
                << (with_truth && strict.truth > 0 ? ", recall " + percent(strict.recall(), 1) : "") << "; grown "
                << percent(grown.predicted_fraction()) << " masked"
                << (with_truth && grown.truth > 0 ? ", recall " + percent(grown.recall(), 1) : "") << "\n";
    per_frame.push_back({{"frame", f->index},
                         {"true_pixels", strict.truth},
                         {"strict", score_json(strict, with_truth)},
                         {"grown", score_json(grown, with_truth)}});
    if (!c.per_frame && strict_total.frames % 50 == 0)
      std::cerr << "qdslam-eval masks: " << f->index + 1 << (total ? " / " + std::to_string(total) : "") << " frames\n";
  }
  if (strict_total.frames == 0) throw InputError("--dataset '" + c.dataset + "': no frames");
  std::cout << "instrument masks over " << strict_total.frames << " frames (every " << c.every << ")"
            << (with_truth ? " against " + truth_dir + " (" + std::to_string(frames_with_truth) +
                                 " with an instrument), margin " + std::to_string(c.margin_px) + " px"
                           : ", no true masks")
            << ":\n";
  for (const auto& [name, s] : {std::pair{"strict", strict_total}, std::pair{"grown", grown_total}}) {
    std::cout << "  " << std::setw(6) << name << ": " << percent(s.predicted_fraction()) << " of the pixels masked";
    if (with_truth)
      std::cout << ", " << percent(s.recall(), 1) << " of the instrument pixels, " << percent(s.beyond_fraction(), 3)
                << " of the pixels beyond the margin";
    std::cout << "\n";
  }
  if (grey_frames > 0) std::cout << "  " << grey_frames << " grey frames: no saturation, so no instrument mask\n";
  if (!c.json.empty()) {
    nlohmann::json j{
        {"dataset", c.dataset},
        {"frames", strict_total.frames},
        {"every", c.every},
        {"margin_px", c.margin_px},
        {"true_masks", with_truth ? truth_dir : ""},
        {"frames_with_instrument", frames_with_truth},
        {"true_fraction",
         with_truth ? static_cast<double>(strict_total.truth) / static_cast<double>(strict_total.pixels) : 0.0},
        {"grey_frames", grey_frames},
        {"strict", score_json(strict_total, with_truth)},
        {"grown", score_json(grown_total, with_truth)},
        {"per_frame", per_frame}};
    write_json_file(c.json, j);
  }
}

}  // namespace qdslam
