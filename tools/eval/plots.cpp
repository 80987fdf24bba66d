// qdslam-eval figures (see plots.hpp).
#include "plots.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"
#include "plot_axes.hpp"

namespace qdslam {
namespace {

void save(const std::string& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, img);
  } catch (const cv::Exception& e) {
    throw IoError(path + ": cannot write the plot (" + e.msg + ")");
  }
  if (!ok) throw IoError(path + ": cannot write the plot (check the folder exists and the name ends in .png)");
}

}  // namespace

void write_cloud_error_plot(const std::string& path, const CloudEvalResult& r) {
  std::vector<double> d = r.distances;
  std::sort(d.begin(), d.end());
  // The range ends a little past the 99.5th percentile so that a few far outliers do not squash
  // the histogram; the cumulative curve still counts them (it stays below 100 % at the edge).
  double top = std::max(percentile_sorted(d, 99.5) * 1.05, r.p85 * 1.2);
  if (!(top > 1e-9 * r.mesh_bbox_diagonal)) top = r.threshold;  // all errors are rounding: show the threshold scale
  const std::vector<double> xt = plot::nice_ticks(0.0, top, 8);
  const double x_step = xt.size() > 1 ? xt[1] - xt[0] : top;
  const double x_hi = std::ceil(top / x_step - 1e-9) * x_step;  // end on a tick
  const int bins = 60;
  std::vector<std::size_t> counts(bins, 0);
  for (double v : d) {
    if (v > x_hi) break;
    ++counts[std::min(static_cast<std::size_t>(v / x_hi * bins), static_cast<std::size_t>(bins - 1))];
  }
  const double peak = static_cast<double>(*std::max_element(counts.begin(), counts.end()));
  const std::vector<double> yt = plot::nice_ticks(0.0, peak * 1.08, 6);
  const double y_hi = std::max(yt.back(), peak * 1.08);

  cv::Mat img(650, 1000, CV_8UC3, cv::Scalar::all(255));
  const plot::Axes ax(cv::Rect(105, 60, 780, 500), 0.0, x_hi, 0.0, y_hi);
  ax.draw_frame(img, "distance to the reference surface (mesh units)", "points per bin");
  for (int b = 0; b < bins; ++b) {
    if (counts[static_cast<std::size_t>(b)] == 0) continue;
    const cv::Point2d p0 = ax.to_pixel(x_hi * b / bins, 0.0);
    const cv::Point2d p1 = ax.to_pixel(x_hi * (b + 1) / bins, static_cast<double>(counts[static_cast<std::size_t>(b)]));
    const cv::Rect bar(cv::Point(static_cast<int>(std::lround(p0.x)) + 1, static_cast<int>(std::lround(p1.y))),
                       cv::Point(static_cast<int>(std::lround(p1.x)), static_cast<int>(std::lround(p0.y))));
    cv::rectangle(img, bar, plot::kBlue, cv::FILLED);
  }
  // Cumulative share on the right axis, mapped into the same pixel rows.
  std::vector<cv::Point2d> cumulative;
  const auto n = static_cast<double>(d.size());
  const int steps = 400;
  for (int k = 0; k <= steps; ++k) {
    const double x = x_hi * k / steps;
    const auto below = static_cast<double>(std::upper_bound(d.begin(), d.end(), x) - d.begin());
    cumulative.emplace_back(x, below / n * y_hi);
  }
  ax.polyline(img, cumulative, plot::kOrange, 2);
  ax.draw_right_axis(img, 0.0, 100.0, "cumulative share of points (%)", plot::kOrange);

  const cv::Point2d p85_top = ax.to_pixel(r.p85, y_hi);
  plot::dashed_line(img, ax.to_pixel(r.p85, 0.0), p85_top, plot::kRed, 2);
  plot::text(img, "85 %: " + plot::short_number(r.p85), {static_cast<int>(p85_top.x) + 6, ax.area().y + 14}, -1, 0, 0.5,
             plot::kRed, 1, true);
  if (r.threshold <= x_hi) {
    const cv::Point2d th_top = ax.to_pixel(r.threshold, y_hi);
    plot::dashed_line(img, ax.to_pixel(r.threshold, 0.0), th_top, plot::kGreen, 1, 4.0, 4.0);
    plot::text(img, "threshold " + plot::short_number(r.threshold), {static_cast<int>(th_top.x) + 6, ax.area().y + 36},
               -1, 0, 0.45, plot::kGreen, 1, true);
  }
  plot::text(img,
             "Cloud to surface: RMSE " + plot::short_number(r.distance.rmse) + ", median " +
                 plot::short_number(r.distance.median) + ", " + std::to_string(d.size()) + " points",
             {ax.area().x + ax.area().width / 2, 28}, 0, 0, 0.65, plot::kBlack, 1);
  const auto beyond = static_cast<std::size_t>(d.end() - std::upper_bound(d.begin(), d.end(), x_hi));
  if (beyond > 0)
    plot::text(img,
               std::to_string(beyond) + " points beyond " + plot::short_number(x_hi) + " (max " +
                   plot::short_number(r.distance.max) + ")",
               {ax.area().x + ax.area().width, ax.area().y + ax.area().height + 58}, 1, 0, 0.45, plot::kGrey);
  save(path, img);
}

void write_trajectory_plot(const std::string& path, const TrajectoryEvalResult& r) {
  // Top view: the plane of the two largest principal axes of the ground-truth positions.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : r.gt_positions) mean += p;
  mean /= static_cast<double>(r.gt_positions.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : r.gt_positions) cov += (p - mean) * (p - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Vector3d e1 = eig.eigenvectors().col(2);
  const Eigen::Vector3d e2 = eig.eigenvectors().col(1);
  auto project = [&](const std::vector<Eigen::Vector3d>& pts) {
    std::vector<cv::Point2d> out;
    for (const auto& p : pts) out.emplace_back((p - mean).dot(e1), (p - mean).dot(e2));
    return out;
  };
  const std::vector<cv::Point2d> gt = project(r.gt_positions);
  const std::vector<cv::Point2d> est = project(r.aligned_positions);
  double u_lo = 1e300, u_hi = -1e300, v_lo = 1e300, v_hi = -1e300;
  for (const auto* set : {&gt, &est})
    for (const auto& p : *set) {
      u_lo = std::min(u_lo, p.x);
      u_hi = std::max(u_hi, p.x);
      v_lo = std::min(v_lo, p.y);
      v_hi = std::max(v_hi, p.y);
    }

  cv::Mat img(1100, 1000, CV_8UC3, cv::Scalar::all(255));
  // Equal scale on both axes: fit the larger relative extent, centre the other.
  const cv::Rect top_area(60, 60, 880, 620);
  const double span_u = std::max(u_hi - u_lo, 1e-12) * 1.08;
  const double span_v = std::max(v_hi - v_lo, 1e-12) * 1.08;
  const double scale = std::min(top_area.width / span_u, top_area.height / span_v);
  const double cu = 0.5 * (u_lo + u_hi), cv_ = 0.5 * (v_lo + v_hi);
  const double half_u = 0.5 * top_area.width / scale, half_v = 0.5 * top_area.height / scale;
  const plot::Axes top(top_area, cu - half_u, cu + half_u, cv_ - half_v, cv_ + half_v);
  cv::rectangle(img, top_area, plot::kBlack, 1);
  top.polyline(img, est, plot::kBlue, 1);
  top.polyline(img, gt, plot::kBlack, 2);
  cv::circle(img, top.to_pixel(gt.front().x, gt.front().y), 6, plot::kGreen, cv::FILLED, cv::LINE_AA);
  plot::legend(
      img, top,
      {{"ground truth", plot::kBlack}, {"estimate (" + to_string(r.options.alignment) + "-aligned)", plot::kBlue}});
  plot::text(img, "start", cv::Point(top.to_pixel(gt.front().x, gt.front().y)) + cv::Point(10, 0), -1, 0, 0.45,
             plot::kGreen);

  // Scale bar: a 1/2/5 length of about a fifth of the view width.
  const double wanted = 2.0 * half_u / 5.0;
  const double mag = std::pow(10.0, std::floor(std::log10(wanted)));
  const double bar = wanted >= 5.0 * mag ? 5.0 * mag : wanted >= 2.0 * mag ? 2.0 * mag : mag;
  const cv::Point b0(top_area.x + 20, top_area.y + top_area.height - 25);
  const cv::Point b1(b0.x + static_cast<int>(std::lround(bar * scale)), b0.y);
  cv::line(img, b0, b1, plot::kBlack, 3);
  cv::line(img, b0 + cv::Point(0, -6), b0 + cv::Point(0, 6), plot::kBlack, 2);
  cv::line(img, b1 + cv::Point(0, -6), b1 + cv::Point(0, 6), plot::kBlack, 2);
  plot::text(img, plot::short_number(bar) + " (GT units)", {(b0.x + b1.x) / 2, b0.y - 10}, 0, 1, 0.5);
  plot::text(img,
             "Top view (GT principal plane): ATE RMSE " + plot::short_number(r.ate.rmse) + " (" +
                 plot::short_number(r.ate_rmse_percent) + " % of the path), " + to_string(r.options.alignment) +
                 " scale " + plot::short_number(r.alignment.s),
             {500, 30}, 0, 0, 0.6);
  plot::text(img, std::to_string(r.matched) + " matched poses", {top_area.x + 10, top_area.y + 16}, -1, 0, 0.45,
             plot::kGrey);

  // ATE over time.
  std::vector<cv::Point2d> ate;
  const double t0 = r.timestamps.front();
  for (std::size_t i = 0; i < r.ate_errors.size(); ++i) ate.emplace_back(r.timestamps[i] - t0, r.ate_errors[i]);
  const double t_hi = std::max(ate.back().x, 1e-9);
  // Errors at rounding level (a perfect estimate) still get a readable axis.
  const double extent = std::max(u_hi - u_lo, v_hi - v_lo);
  const plot::Axes bottom(cv::Rect(100, 760, 840, 260), 0.0, t_hi, 0.0, std::max(r.ate.max * 1.1, 1e-6 * extent));
  bottom.draw_frame(img, "time since the first matched pose (s)", "ATE (GT units)");
  plot::text(img, "Absolute trajectory error over time", {500, 740}, 0, 0, 0.6);
  bottom.polyline(img, ate, plot::kBlue, 2);
  const cv::Point2d r0 = bottom.to_pixel(0.0, r.ate.rmse), r1 = bottom.to_pixel(t_hi, r.ate.rmse);
  plot::dashed_line(img, r0, r1, plot::kRed, 1);
  plot::text(img, "RMSE " + plot::short_number(r.ate.rmse), cv::Point(r0) + cv::Point(8, -8), -1, 1, 0.5, plot::kRed, 1,
             true);
  save(path, img);
}

}  // namespace qdslam
