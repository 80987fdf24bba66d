// Minimal 2D plotting on an OpenCV image: a rectangular axes area mapping data to pixels, "nice"
// tick positions with labels, dashed lines and rotated text. Just enough for qdslam-eval's figures.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace qdslam::plot {

inline const cv::Scalar kBlack(0, 0, 0);
inline const cv::Scalar kGrey(150, 150, 150);
inline const cv::Scalar kLightGrey(225, 225, 225);
inline const cv::Scalar kBlue(180, 119, 31);    // BGR of matplotlib's C0
inline const cv::Scalar kOrange(14, 127, 255);  // C1
inline const cv::Scalar kRed(40, 39, 214);      // C3
inline const cv::Scalar kGreen(44, 160, 44);    // C2

// Tick positions covering [lo, hi] at a 1/2/5·10^k step giving about `target` intervals.
std::vector<double> nice_ticks(double lo, double hi, int target = 6);
// Step-aware label: as many decimals as the tick step needs.
std::string tick_label(double value, double step);
// Short number for annotations (4 significant digits).
std::string short_number(double value);

// Text with its anchor: align_x -1 left, 0 centre, 1 right; align_y -1 top, 0 middle, 1 bottom.
// `boxed` paints a white box behind the text so that it stays readable over curves.
void text(cv::Mat& img, const std::string& s, cv::Point anchor, int align_x, int align_y, double scale = 0.5,
          const cv::Scalar& colour = kBlack, int thickness = 1, bool boxed = false);
// Text turned 90° anticlockwise (for y-axis labels), centred on `centre`.
void vertical_text(cv::Mat& img, const std::string& s, cv::Point centre, double scale = 0.5,
                   const cv::Scalar& colour = kBlack);
void dashed_line(cv::Mat& img, cv::Point2d a, cv::Point2d b, const cv::Scalar& colour, int thickness = 1,
                 double dash = 8.0, double gap = 5.0);

// An axes rectangle in pixels with data ranges; y grows upwards.
class Axes {
 public:
  Axes(cv::Rect area, double x_lo, double x_hi, double y_lo, double y_hi);

  cv::Point2d to_pixel(double x, double y) const;
  const cv::Rect& area() const { return area_; }
  double x_lo() const { return x_lo_; }
  double x_hi() const { return x_hi_; }
  double y_lo() const { return y_lo_; }
  double y_hi() const { return y_hi_; }

  // Frame, ticks and tick labels on the bottom and left, light grid lines, axis labels.
  void draw_frame(cv::Mat& img, const std::string& x_label, const std::string& y_label, bool grid = true) const;
  // Ticks and labels of a second y range on the right edge (e.g. cumulative %), in `colour`.
  void draw_right_axis(cv::Mat& img, double lo, double hi, const std::string& label, const cv::Scalar& colour) const;
  // Polyline through data points, clipped to the area.
  void polyline(cv::Mat& img, const std::vector<cv::Point2d>& data, const cv::Scalar& colour, int thickness = 2) const;

 private:
  cv::Rect area_;
  double x_lo_, x_hi_, y_lo_, y_hi_;
};

// A legend box in the top-right corner of `axes`: one coloured line sample per entry.
void legend(cv::Mat& img, const Axes& axes, const std::vector<std::pair<std::string, cv::Scalar>>& entries);

}  // namespace qdslam::plot
