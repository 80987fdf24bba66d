// Plot primitives (see plot_axes.hpp).
#include "plot_axes.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

namespace qdslam::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

double nice_step(double span, int target) {
  const double raw = span / std::max(target, 1);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double f = raw / mag;
  return (f < 1.5 ? 1.0 : f < 3.5 ? 2.0 : f < 7.5 ? 5.0 : 10.0) * mag;
}

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int target) {
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return {lo};
  const double step = nice_step(hi - lo, target);
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step - 1e-9) * step; t <= hi + 1e-9 * step; t += step)
    ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  return ticks;
}

std::string tick_label(double value, double step) {
  const int decimals = std::max(static_cast<int>(-std::floor(std::log10(std::abs(step)) + 1e-9)), 0);
  char buf[64];
  if (decimals > 5)
    std::snprintf(buf, sizeof buf, "%.3g", value);
  else
    std::snprintf(buf, sizeof buf, "%.*f", decimals, value);
  return buf;
}

std::string short_number(double value) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g", value);
  return buf;
}

void text(cv::Mat& img, const std::string& s, cv::Point anchor, int align_x, int align_y, double scale,
          const cv::Scalar& colour, int thickness, bool boxed) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(s, kFont, scale, thickness, &baseline);
  const int x = anchor.x - (align_x + 1) * size.width / 2;
  const int y = anchor.y + (1 - align_y) * size.height / 2;
  if (boxed)
    cv::rectangle(img, cv::Rect(x - 3, y - size.height - 3, size.width + 6, size.height + baseline + 4),
                  cv::Scalar::all(255), cv::FILLED);
  cv::putText(img, s, {x, y}, kFont, scale, colour, thickness, cv::LINE_AA);
}

void vertical_text(cv::Mat& img, const std::string& s, cv::Point centre, double scale, const cv::Scalar& colour) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(s, kFont, scale, 1, &baseline);
  cv::Mat patch(size.height + baseline + 4, size.width + 4, img.type(), cv::Scalar::all(255));
  cv::putText(patch, s, {2, size.height + 2}, kFont, scale, colour, 1, cv::LINE_AA);
  cv::Mat turned;
  cv::rotate(patch, turned, cv::ROTATE_90_COUNTERCLOCKWISE);
  const cv::Rect target(centre.x - turned.cols / 2, centre.y - turned.rows / 2, turned.cols, turned.rows);
  const cv::Rect inside = target & cv::Rect(0, 0, img.cols, img.rows);
  if (inside.area() == 0) return;
  cv::Mat dst = img(inside);
  cv::Mat src = turned(cv::Rect(inside.x - target.x, inside.y - target.y, inside.width, inside.height));
  cv::min(dst, src, dst);  // dark text over whatever is there (background is white)
}

void dashed_line(cv::Mat& img, cv::Point2d a, cv::Point2d b, const cv::Scalar& colour, int thickness, double dash,
                 double gap) {
  const cv::Point2d d = b - a;
  const double len = std::hypot(d.x, d.y);
  if (len <= 0.0) return;
  const cv::Point2d u = d / len;
  for (double s = 0.0; s < len; s += dash + gap) {
    const double e = std::min(s + dash, len);
    cv::line(img, a + u * s, a + u * e, colour, thickness, cv::LINE_AA);
  }
}

Axes::Axes(cv::Rect area, double x_lo, double x_hi, double y_lo, double y_hi)
    : area_(area),
      x_lo_(x_lo),
      x_hi_(x_hi > x_lo ? x_hi : x_lo + 1.0),
      y_lo_(y_lo),
      y_hi_(y_hi > y_lo ? y_hi : y_lo + 1.0) {}

cv::Point2d Axes::to_pixel(double x, double y) const {
  return {area_.x + (x - x_lo_) / (x_hi_ - x_lo_) * area_.width,
          area_.y + area_.height - (y - y_lo_) / (y_hi_ - y_lo_) * area_.height};
}

void Axes::draw_frame(cv::Mat& img, const std::string& x_label, const std::string& y_label, bool grid) const {
  const std::vector<double> xt = nice_ticks(x_lo_, x_hi_, 8);
  const std::vector<double> yt = nice_ticks(y_lo_, y_hi_, 6);
  const double xs = xt.size() > 1 ? xt[1] - xt[0] : 1.0;
  const double ys = yt.size() > 1 ? yt[1] - yt[0] : 1.0;
  const int bottom = area_.y + area_.height;
  for (double t : xt) {
    const int px = static_cast<int>(std::lround(to_pixel(t, y_lo_).x));
    if (grid) cv::line(img, {px, area_.y}, {px, bottom}, kLightGrey, 1);
    cv::line(img, {px, bottom}, {px, bottom + 5}, kBlack, 1);
    text(img, tick_label(t, xs), {px, bottom + 9}, 0, -1, 0.45);
  }
  int widest = 0;
  for (double t : yt) {
    const int py = static_cast<int>(std::lround(to_pixel(x_lo_, t).y));
    if (grid) cv::line(img, {area_.x, py}, {area_.x + area_.width, py}, kLightGrey, 1);
    cv::line(img, {area_.x - 5, py}, {area_.x, py}, kBlack, 1);
    const std::string s = tick_label(t, ys);
    int baseline = 0;
    widest = std::max(widest, cv::getTextSize(s, kFont, 0.45, 1, &baseline).width);
    text(img, s, {area_.x - 9, py}, 1, 0, 0.45);
  }
  cv::rectangle(img, area_, kBlack, 1);
  text(img, x_label, {area_.x + area_.width / 2, bottom + 34}, 0, -1, 0.55);
  vertical_text(img, y_label, {area_.x - widest - 26, area_.y + area_.height / 2}, 0.55);
}

void Axes::draw_right_axis(cv::Mat& img, double lo, double hi, const std::string& label,
                           const cv::Scalar& colour) const {
  const std::vector<double> t = nice_ticks(lo, hi, 5);
  const double step = t.size() > 1 ? t[1] - t[0] : 1.0;
  const int right = area_.x + area_.width;
  int widest = 0;
  for (double v : t) {
    const int py = static_cast<int>(std::lround(area_.y + area_.height - (v - lo) / (hi - lo) * area_.height));
    cv::line(img, {right, py}, {right + 5, py}, colour, 1);
    const std::string s = tick_label(v, step);
    int baseline = 0;
    widest = std::max(widest, cv::getTextSize(s, kFont, 0.45, 1, &baseline).width);
    text(img, s, {right + 9, py}, -1, 0, 0.45, colour);
  }
  vertical_text(img, label, {right + widest + 28, area_.y + area_.height / 2}, 0.55, colour);
}

void Axes::polyline(cv::Mat& img, const std::vector<cv::Point2d>& data, const cv::Scalar& colour, int thickness) const {
  if (data.size() < 2) return;
  std::vector<cv::Point> px;
  px.reserve(data.size());
  for (const auto& p : data) {
    const cv::Point2d q = to_pixel(p.x, p.y);
    px.emplace_back(static_cast<int>(std::lround(q.x)), static_cast<int>(std::lround(q.y)));
  }
  cv::Mat roi = img(area_);
  for (auto& p : px) p -= area_.tl();
  cv::polylines(roi, px, false, colour, thickness, cv::LINE_AA);
}

void legend(cv::Mat& img, const Axes& axes, const std::vector<std::pair<std::string, cv::Scalar>>& entries) {
  int width = 0;
  for (const auto& [name, colour] : entries) {
    int baseline = 0;
    width = std::max(width, cv::getTextSize(name, kFont, 0.5, 1, &baseline).width);
  }
  const int row = 22;
  const cv::Rect box(axes.area().x + axes.area().width - width - 62, axes.area().y + 10, width + 52,
                     row * static_cast<int>(entries.size()) + 10);
  cv::rectangle(img, box, cv::Scalar::all(255), cv::FILLED);
  cv::rectangle(img, box, kGrey, 1);
  for (std::size_t i = 0; i < entries.size(); ++i) {
    const int y = box.y + 5 + row / 2 + static_cast<int>(i) * row;
    cv::line(img, {box.x + 8, y}, {box.x + 34, y}, entries[i].second, 2, cv::LINE_AA);
    text(img, entries[i].first, {box.x + 42, y}, -1, 0, 0.5);
  }
}

}  // namespace qdslam::plot
