// FrameData construction (see frame_builder.hpp).
#include "core/tracking/frame_builder.hpp"

#include <algorithm>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"

namespace qdslam {
namespace {
constexpr int kThumbWidth = 40, kThumbHeight = 30;  // small blurry image for relocalisation (as PTAM)
}

FrameBuilder::FrameBuilder(const PreprocessConfig& preprocess, const FeatureConfig& features,
                           const PinholeCamera& camera, bool keep_images, bool defer_densification_masks)
    : preprocess_(preprocess),
      orb_(features),
      camera_(camera),
      keep_images_(keep_images),
      defer_masks_(defer_densification_masks) {}

FrameDataPtr FrameBuilder::build(const cv::Mat& image, std::size_t frame_index, double timestamp,
                                 const cv::Mat& extra_mask, FrameBuildTimes* times) const {
  if (image.empty()) throw InputError("frame " + std::to_string(frame_index) + " is empty");
  if (image.cols != camera_.width() || image.rows != camera_.height()) {
    throw InputError("frame " + std::to_string(frame_index) + " is " + std::to_string(image.cols) + "x" +
                     std::to_string(image.rows) + " but the calibration is for " + std::to_string(camera_.width()) +
                     "x" + std::to_string(camera_.height()));
  }
  CpuLap clock;
  auto lap = [&clock, times](double FrameBuildTimes::*step) {
    if (times) clock(times->*step);
  };
  auto f = std::make_shared<FrameData>();
  f->frame_index = frame_index;
  f->timestamp = timestamp;
  f->width = image.cols;
  f->height = image.rows;
  if (!extra_mask.empty() && (extra_mask.size() != image.size() || extra_mask.type() != CV_8UC1))
    throw InputError("the data set's mask is not an 8-bit " + std::to_string(image.cols) + "x" +
                     std::to_string(image.rows) + " image");
  // A BGRA image is converted once: the colour kept and the deferred masks read the BGR one.
  cv::Mat input = image;
  if (image.channels() == 4) cv::cvtColor(image, input, cv::COLOR_BGRA2BGR);
  // Without kept images nothing is densified: the densification's masks are never needed.
  const bool now = keep_images_ && !defer_masks_;
  PreprocessedFrame pre = preprocess_.process(input, now ? PreprocessParts::kAll : PreprocessParts::kTracking);
  f->gray = pre.gray;
  cv::Mat feature_mask = pre.valid_mask;
  f->valid_mask = pre.dense_valid_mask;
  f->instrument_mask = pre.instrument_coarse;
  if (keep_images_ && defer_masks_) f->view_mask = pre.fov_mask;
  if (!extra_mask.empty()) {
    // Not in place: the pre-processing masks are read-only (may be shared). Masks that share a
    // buffer (none left out) are combined once.
    auto narrowed = [&extra_mask](const cv::Mat& m) {
      cv::Mat combined;
      cv::bitwise_and(m, extra_mask, combined);
      return combined;
    };
    const cv::Mat original = feature_mask;
    feature_mask = narrowed(original);
    auto narrow = [&](cv::Mat& m) {
      if (!m.empty()) m = m.data == original.data ? feature_mask : narrowed(m);
    };
    narrow(f->valid_mask);
    narrow(f->view_mask);
  }
  if (input.channels() == 3) f->color = input;
  lap(&FrameBuildTimes::preprocess_ms);

  FrameFeatures feats = orb_.extract(f->gray, feature_mask, times ? &times->orb : nullptr);
  lap(&FrameBuildTimes::orb_ms);
  if (times) times->orb_ms += times->orb.other_threads_ms;  // the levels other threads described
  f->keypoints = std::move(feats.keypoints);
  f->descriptors = feats.descriptors;
  f->level_scales = std::move(feats.level_scales);
  f->normalized.reserve(f->keypoints.size());
  // Keypoints whose undistortion fails (far outside a strongly distorted image) are kept with a
  // NaN coordinate and are never matched: dropping them would shift indices shared with descriptors.
  for (const auto& kp : f->keypoints) {
    const auto ray = camera_.unproject({kp.pt.x, kp.pt.y});
    f->normalized.push_back(ray ? Eigen::Vector2d(ray->x(), ray->y())
                                : Eigen::Vector2d(std::numeric_limits<double>::quiet_NaN(), 0.0));
  }
  f->grid = FeatureGrid(f->keypoints, f->width, f->height, 16);
  if (image.channels() == 3 && image.depth() == CV_8U) {
    f->keypoint_colors.reserve(f->keypoints.size());
    for (const auto& kp : f->keypoints) {
      const int x = std::clamp(cvRound(kp.pt.x), 0, image.cols - 1), y = std::clamp(cvRound(kp.pt.y), 0, image.rows - 1);
      f->keypoint_colors.push_back(image.at<cv::Vec3b>(y, x));
    }
  }

  cv::Mat small;
  cv::resize(f->gray, small, cv::Size(kThumbWidth, kThumbHeight), 0, 0, cv::INTER_AREA);
  small.convertTo(small, CV_32F);
  cv::GaussianBlur(small, small, cv::Size(5, 5), 1.5);
  small -= cv::mean(small)[0];
  const double norm = cv::norm(small);
  if (norm > 1e-6) small /= norm;
  f->thumbnail = small;
  if (!keep_images_) {
    f->gray.release();
    f->valid_mask.release();
    f->instrument_mask.release();
    f->color.release();
  }
  lap(&FrameBuildTimes::rest_ms);
  return f;
}

FrameDataPtr FrameBuilder::with_densification_masks(const FrameDataPtr& frame) const {
  if (!frame || frame->view_mask.empty()) return frame;
  auto f = std::make_shared<FrameData>(*frame);
  // The image the pre-processing saw: the BGR one, or a grey source's own (gray is its copy).
  DensificationMasks m = preprocess_.densification_masks(f->color.empty() ? f->gray : f->color, f->view_mask);
  f->valid_mask = std::move(m.valid);
  f->instrument_mask = std::move(m.instrument_coarse);
  f->view_mask.release();
  return f;
}

double thumbnail_similarity(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty() || a.size() != b.size()) return -1.0;
  return a.dot(b);
}

}  // namespace qdslam
