// Frame pre-processing (paper §II-B): specular-highlight mask, monochrome conversion and the
// endoscope's field-of-view mask, computed once per frame before feature extraction.
#pragma once

#include <memory>
#include <mutex>
#include <opencv2/core.hpp>

#include "core/image/preprocess_config.hpp"

namespace qdslam {

// What Preprocessor::process computes: everything, or what tracking reads (the densification's
// masks left empty: densification_masks() makes them later, for the keyframes alone).
enum class PreprocessParts { kAll, kTracking };

// The densification's masks of a frame (see PreprocessedFrame::dense_valid_mask, instrument_coarse).
struct DensificationMasks {
  cv::Mat valid;
  cv::Mat instrument_coarse;
};

// All masks are CV_8U, the size of the input, 0 or 255.
struct PreprocessedFrame {
  cv::Mat gray;           // CV_8U monochrome image for feature detection
  cv::Mat specular_mask;  // 255 = specular highlight (dilated)
  cv::Mat fov_mask;       // 255 = inside the endoscope's field of view
  cv::Mat valid_mask;     // fov_mask & ~specular_mask: where features may be used
  cv::Mat dense_valid_mask;  // fov_mask & ~(highlights grown by their halo only): where densification may match
  cv::Mat instrument_mask;   // 255 = instrument (instrument_masks().strict); empty when none was found.
                             // valid_mask leaves it out; dense_valid_mask leaves out the grown one.
  cv::Mat instrument_coarse;  // the grown instrument on the grid (instrument_masks().coarse), for the
                              // hole filling; empty when none was found.
  // dense_valid_mask and instrument_coarse are empty after PreprocessParts::kTracking.
  // fov_mask, valid_mask and dense_valid_mask are read-only: the last two are fov_mask's buffer when there is no
  // highlight, and a frame entirely in view gets the Preprocessor's one shared all-255 mask (a
  // keyframe keeps its masks for densification: a fresh full-size buffer per frame would be faulted
  // in page by page, every frame). Clone before changing them.
};

class Preprocessor {
 public:
  // Throws ConfigError (key, value, allowed range) for an invalid configuration.
  explicit Preprocessor(PreprocessConfig config);

  // Accepts 8-bit BGR, BGRA (alpha ignored) or single-channel images. The outputs never share
  // memory with the input. Thread-safe. Throws InputError for an empty image, a depth other than 8 bits or a
  // channel count other than 1, 3 or 4.
  PreprocessedFrame process(const cv::Mat& image, PreprocessParts parts = PreprocessParts::kAll) const;

  // The densification's masks of `image` (as given to process()) within `view` (its fov_mask,
  // optionally narrowed by a data set's mask): what process() computes with PreprocessParts::kAll
  // beyond kTracking, with view in place of fov_mask. Apart because tracking does not read them
  // and only keyframes are densified: on an HD frame they cost a millisecond of the tracking
  // thread's budget, paid on the mapping thread for the keyframes instead. Thread-safe; throws
  // InputError as process() does, and for a view that is not a CV_8U mask of the image's size.
  DensificationMasks densification_masks(const cv::Mat& image, const cv::Mat& view) const;

  const PreprocessConfig& config() const { return config_; }

 private:
  PreprocessConfig config_;
  bool green_blue_ = true;
  cv::Mat specular_kernel_;  // empty when no dilation
  cv::Mat fov_kernel_;       // empty when no erosion
  // The all-255 mask of the last frame size, shared by every frame entirely in view (copies of
  // the Preprocessor share it too).
  struct FullView {
    std::mutex mutex;
    cv::Mat mask;
  };
  std::shared_ptr<FullView> full_view_ = std::make_shared<FullView>();
  cv::Mat full_view(cv::Size size) const;
};

// The building blocks of Preprocessor::process, for tools and tests. `bgr` is CV_8UC3.

// (G + B) / 2 rounded half up: green and blue carry the most tissue contrast (paper §II-B).
cv::Mat green_blue_gray(const cv::Mat& bgr);

// 255 where HSV saturation <= max_saturation and value >= min_value (OpenCV 8-bit HSV), before
// any dilation.
cv::Mat specular_highlights(const cv::Mat& bgr, int max_saturation, int min_value);

// The densifier's specular mask: the highlights of `highlights` (255 = specular, before any
// dilation; `box` bounds them) grown by halo_px, and the broad ones (wider than 2 halo_px + 1)
// by kBroadHighlightHalo x halo_px.
inline constexpr int kBroadHighlightHalo = 4;
cv::Mat dense_highlight_mask(const cv::Mat& highlights, const cv::Rect& box, int halo_px);

// Surgical instruments in a BGR frame: `strict` is 255 over the connected regions of metallic grey
// pixels (HSV saturation <= max_saturation, value in [kInstrumentMinValue, kInstrumentMaxValue]) of
// at least min_area x the frame, grown by dilation_px; all empty when there is none. The grown mask
// (grown()) adds to each region the pixels of saturation <= grow_saturation connected to it
// (hysteresis), the bound at most kInstrumentGrowTissueShare x the frame's median saturation; what
// it adds is `added` over the frame's rectangle `added_at` (empty when nothing, or when that bound
// is <= max_saturation). `coarse`: the grown mask on the grid, one pixel per kInstrumentStep x
// kInstrumentStep cell, dilated by whole cells (what a keyframe keeps for the hole filling).
// Found on a grid of every kInstrumentStep-th pixel (instruments are large; the full image would
// cost the tracking budget milliseconds), so the outlines are blocky within that step.
inline constexpr int kInstrumentStep = 4;
inline constexpr int kInstrumentMinValue = 30;
inline constexpr int kInstrumentMaxValue = 230;
inline constexpr double kInstrumentGrowTissueShare = 0.3;
struct InstrumentMasks {
  cv::Mat strict, added, coarse;
  cv::Rect added_at;
  cv::Mat grown() const;  // strict | added (strict's buffer when nothing is added)
};
InstrumentMasks instrument_masks(const cv::Mat& bgr, int max_saturation, double min_area, int dilation_px,
                                 int grow_saturation);
// instrument_masks(...).strict.
cv::Mat instrument_mask(const cv::Mat& bgr, int max_saturation, double min_area, int dilation_px);

// cv::erode or cv::dilate (op: cv::MORPH_ERODE or cv::MORPH_DILATE; default anchor and border,
// one iteration) of an 8-bit single-channel image, with the same result, computed only where it
// can change something: in 32x32 tiles whose neighbourhood within the kernel's reach is not of
// one value. A mask of large regions (the field of view, instruments) changes only along their
// borders, a small part of an HD frame. A view into a larger image is filtered as an image of its
// own (OpenCV's functions also read the pixels around a view). Throws InputError for another image
// type or a kernel of even size.
cv::Mat morphology_near_edges(const cv::Mat& image, int op, const cv::Mat& kernel);

// cv::dilate of an 8-bit single-channel image by `kernel` (default anchor, one iteration, pixels
// outside the image not counted: OpenCV's default border for a dilation), in place and with the
// same result, for a kernel whose every non-empty row is one run of non-zero elements centred on
// its middle column (a disc from cv::getStructuringElement(MORPH_ELLIPSE), a rectangle). The
// dilation is then the maximum over the kernel's rows of each row's running maximum, the running
// maxima of radius k built from those of radius k - 1 with two loads: a few vector operations per
// pixel where OpenCV's filter loads every element of the kernel (97 for the 11 x 11 disc). Another
// kernel falls back to cv::dilate. A view is dilated as an image of its own. Throws InputError for
// another image type or a kernel of even size.
void dilate_in_place(cv::Mat& image, const cv::Mat& kernel);

// Field of view from a brightness image (max(B,G,R), or the grey image of a monochrome camera):
// of the 8-connected regions brighter than dark_threshold, the one whose outer border encloses
// the largest area, with its holes filled (dark tissue inside the view is still inside it),
// eroded by a disc of radius erosion_px. All zero when no
// pixel is brighter than the threshold. The image border does not erode the mask: a view clipped
// by the sensor has no dark rim there.
cv::Mat field_of_view_mask(const cv::Mat& brightness, int dark_threshold, int erosion_px);

}  // namespace qdslam
