// Frame pre-processing parameters (paper §II-B): specular mask, monochrome conversion,
// endoscope field-of-view mask.
#pragma once

#include <string>

#include "core/base/config.hpp"

namespace qdslam {

struct PreprocessConfig {
  // Specular highlights: HSV saturation low AND value high (OpenCV 8-bit HSV scale, 0..255).
  int specular_max_saturation = 40;   // pixels with S <= this ...
  int specular_min_value = 220;       // ... and V >= this are specular
  int specular_dilation_px = 5;       // grow the mask: features near a highlight are unreliable too
  // The densifier's mask grows highlights by their halo only (this for sparkles, 4 x this for
  // broad highlights): its matcher leaves masked pixels out of a window rather than dropping the
  // window, so the surface between sparkles is kept.
  int dense_specular_dilation_px = 2;
  // Monochrome = (G + B) / 2: highest tissue contrast (paper §II-B); "bgr_gray" = OpenCV's luma.
  std::string monochrome = "green_blue";
  // Surgical instruments (metallic grey: saturation at or below this, neither dark nor specular),
  // in regions of at least instrument_min_area of the frame, grown by instrument_dilation_px; left
  // out of features and densification (docs/dense.md, "Instruments").
  bool instrument_mask = true;
  int instrument_max_saturation = 15;
  double instrument_min_area = 0.01;
  int instrument_dilation_px = 3;
  // Hysteresis, for densification only: a region found by instrument_max_saturation also takes
  // the connected pixels of saturation at or below this (thin jaws and tips, tinted by the tissue
  // around them); <= instrument_max_saturation: off. Tracking's features keep the strict mask: on
  // pale real tissue next to a false grey region the growth took features a fragile sequence needed.
  int instrument_grow_saturation = 45;
  // Field of view: pixels darker than this (max of B,G,R) belong to the endoscope's black border;
  // the mask keeps the largest bright connected region and is eroded by fov_erosion_px.
  bool fov_mask = true;
  int fov_dark_threshold = 12;
  int fov_erosion_px = 8;

  template <class V>
  void visit(V& v) {
    v("specular_max_saturation", specular_max_saturation, "HSV saturation at or below which a bright pixel is specular",
      in_range(0, 255));
    v("specular_min_value", specular_min_value, "HSV value at or above which a low-saturation pixel is specular",
      in_range(0, 255));
    v("specular_dilation_px", specular_dilation_px, "dilation radius of the specular mask for features (px)",
      in_range(0, 50));
    v("dense_specular_dilation_px", dense_specular_dilation_px,
      "dilation radius of the specular mask for densification: a sparkle's halo (px; broad highlights get 4x)", in_range(0, 50));
    v("monochrome", monochrome, "grey conversion: mean of green and blue (paper) or OpenCV luma",
      OneOf{"green_blue", "bgr_gray"});
    v("instrument_mask", instrument_mask,
      "mask surgical instruments (large metallic grey regions) out of features and densification");
    v("instrument_max_saturation", instrument_max_saturation,
      "HSV saturation at or below which a pixel that is neither dark nor specular may be an instrument",
      in_range(0, 255));
    v("instrument_min_area", instrument_min_area,
      "smallest grey region, as a fraction of the frame, taken for an instrument", in_range(0.0, 1.0));
    v("instrument_dilation_px", instrument_dilation_px, "growth of the instrument mask (px): its blended rim",
      in_range(0, 50));
    v("instrument_grow_saturation", instrument_grow_saturation,
      "HSV saturation at or below which pixels connected to an instrument region join it in densification's "
      "mask (thin jaws and tips; <= instrument_max_saturation: off)",
      in_range(0, 255));
    v("fov_mask", fov_mask, "mask the endoscope's dark border / circular field of view");
    v("fov_dark_threshold", fov_dark_threshold, "max(B,G,R) below which a pixel is outside the field of view",
      in_range(0, 254));
    v("fov_erosion_px", fov_erosion_px, "erosion of the field-of-view mask (px)", in_range(0, 100));
  }
};

}  // namespace qdslam
