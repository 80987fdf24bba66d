// The image pyramid the coarse-to-fine densification matches on (DensifyConfig::match_level):
// cv::pyrDown's levels (the same filter and rounding, computed on the calling thread: see
// image_pyramid.cpp for why not cv::pyrDown itself), whose pixel x' is centred on pixel 2x' of the
// level below (PinholeCamera::pyramid_level gives the camera that goes with them).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace qdslam {

// 8-bit `image` (any channels) halved `level` times as cv::pyrDown does (empty stays empty;
// level 0 returns it as it is).
cv::Mat pyramid_image(const cv::Mat& image, int level);

// Valid mask `valid` (8-bit, 255 = usable) on pyramid level `level`: a level pixel is usable only
// when every pixel under its pyrDown kernel (5 x 5 around pixel 2x of the level below) is, so that
// a highlight or the rim of the view does not leak into the coarse windows. Empty stays empty.
cv::Mat pyramid_mask(const cv::Mat& valid, int level);

// Keypoints of an image moved to its pyramid level `level` (position and size / 2^level).
void pyramid_keypoints(std::vector<cv::KeyPoint>& keypoints, int level);

}  // namespace qdslam
