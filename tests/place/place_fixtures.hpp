// Shared test data for the place-recognition tests: random blob textures (a "place" each), a
// moved and noisy view of one, their ORB descriptors, and a small vocabulary trained once on
// textures the tests never query with.
#pragma once

#include <opencv2/imgproc.hpp>

#include "core/features/orb_extractor.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam::test {

inline constexpr int kWidth = 320, kHeight = 240;

// Random discs and rectangles of random grey on a noise background, smoothed a little.
inline cv::Mat textured_image(unsigned seed, int w = kWidth, int h = kHeight) {
  cv::RNG rng(seed * 7919u + 17u);
  cv::Mat img(h, w, CV_8UC1);
  rng.fill(img, cv::RNG::UNIFORM, 90, 160);
  for (int i = 0; i < w * h / 300; ++i) {
    const cv::Point c(rng.uniform(0, w), rng.uniform(0, h));
    const int r = rng.uniform(3, 15);
    const cv::Scalar v(rng.uniform(0, 256));
    if (i % 2) {
      cv::circle(img, c, r, v, cv::FILLED);
    } else {
      cv::rectangle(img, c, c + cv::Point(r, rng.uniform(3, 15)), v, cv::FILLED);
    }
  }
  cv::GaussianBlur(img, img, cv::Size(3, 3), 0.8);
  return img;
}

// The same place seen again: shifted by a few pixels, rotated by 2 degrees, with sensor noise.
inline cv::Mat moved_view(const cv::Mat& img, unsigned seed) {
  cv::Mat m = cv::getRotationMatrix2D(cv::Point2f(img.cols / 2.0f, img.rows / 2.0f), 2.0, 1.0);
  m.at<double>(0, 2) += 6.3;
  m.at<double>(1, 2) -= 4.1;
  cv::Mat out;
  cv::warpAffine(img, out, m, img.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  cv::Mat noise(img.size(), CV_16SC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 4);
  cv::Mat out16;
  out.convertTo(out16, CV_16SC1);
  out16 += noise;
  out16.convertTo(out, CV_8UC1);
  return out;
}

inline cv::Mat descriptors_of(const cv::Mat& img) {
  FeatureConfig c;
  c.num_features = 1000;
  static const OrbExtractor orb(c);
  return orb.extract(img).descriptors;
}

inline VocabularyParams small_params() {
  VocabularyParams p;
  p.branching = 10;
  p.levels = 4;
  p.seed = 5;
  return p;
}

// Training textures use seeds 1000.., the tests' places seeds below 1000.
inline std::vector<cv::Mat> training_descriptors(int images = 16) {
  std::vector<cv::Mat> d;
  for (int i = 0; i < images; ++i) d.push_back(descriptors_of(textured_image(1000u + static_cast<unsigned>(i))));
  return d;
}

inline const Vocabulary& small_vocabulary() {
  static const Vocabulary v = Vocabulary::train(training_descriptors(), small_params());
  return v;
}

}  // namespace qdslam::test
