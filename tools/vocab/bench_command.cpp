// qdslam-vocab bench: load, transform and query times of a vocabulary, and a recognition check on
// a real sequence: every n-th frame is a keyframe, every other frame queries them, and a hit is a
// top result among the two keyframes nearest in time (the same for the tracker's thumbnails).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/io/calibration.hpp"
#include "core/place/keyframe_database.hpp"
#include "core/place/vocabulary.hpp"
#include "core/tracking/frame_builder.hpp"

namespace qdslam::vocab {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

std::string default_mask(const std::string& frames) {
  for (const auto& e : fs::directory_iterator(frames))
    if (e.is_regular_file() && e.path().filename().string().find("mask") != std::string::npos) return e.path().string();
  return {};
}

// Indices of the two keyframes nearest to frame q in time (by position in the sequence).
std::array<std::size_t, 2> nearest_two(const std::vector<std::size_t>& keyframes, std::size_t q) {
  std::vector<std::size_t> order(keyframes.size());
  std::iota(order.begin(), order.end(), 0);
  auto dist = [&](std::size_t k) { return keyframes[k] > q ? keyframes[k] - q : q - keyframes[k]; };
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return dist(a) < dist(b); });
  return {keyframes[order[0]], keyframes[order.size() > 1 ? order[1] : order[0]]};
}

}  // namespace

int run_bench(const BenchCommand& c) {
  // Load time (the first load also warms the page cache; the median is of warm loads).
  std::vector<double> loads;
  Vocabulary voc;
  for (int i = 0; i < 21; ++i) {
    const auto t = Clock::now();
    voc = Vocabulary::load(c.vocabulary);
    loads.push_back(ms_since(t));
  }
  std::printf("vocabulary %s: k=%d L=%d, %zu words, %ju bytes\n", c.vocabulary.c_str(), voc.branching(), voc.levels(),
              voc.num_words(), static_cast<std::uintmax_t>(fs::file_size(c.vocabulary)));
  std::printf("load: first %.2f ms, median of 20 more %.2f ms\n", loads.front(),
              median({loads.begin() + 1, loads.end()}));

  const std::vector<fs::path> images = list_images({c.frames});
  const cv::Mat first = cv::imread(images.front().string(), cv::IMREAD_COLOR);
  if (first.empty()) throw IoError(images.front().string() + ": cannot read the image");
  CameraIntrinsics k;
  if (!c.calibration.empty()) {
    k = read_calibration(c.calibration);
  } else {
    k.width = first.cols;
    k.height = first.rows;
    k.fx = k.fy = first.cols;
    k.cx = first.cols / 2.0;
    k.cy = first.rows / 2.0;
  }
  const std::string mask_file = c.mask.empty() ? default_mask(c.frames) : c.mask;
  cv::Mat mask;
  if (!mask_file.empty()) {
    mask = cv::imread(mask_file, cv::IMREAD_GRAYSCALE);
    if (mask.empty()) throw IoError(mask_file + ": cannot read the mask");
  }
  const FrameBuilder builder(PreprocessConfig{}, FeatureConfig{}, PinholeCamera(k));
  std::printf("building %zu frames with the tracker's FrameBuilder (mask: %s)\n", images.size(),
              mask_file.empty() ? "none" : mask_file.c_str());
  std::fflush(stdout);

  // Frames rotated about the image centre: the mask turns with the image (the field stop is round).
  const cv::Mat roll =
      cv::getRotationMatrix2D(cv::Point2f((k.width - 1) / 2.0f, (k.height - 1) / 2.0f), c.rotate_queries, 1.0);
  auto rotated = [&](const cv::Mat& m, int interpolation) {
    cv::Mat out;
    cv::warpAffine(m, out, roll, m.size(), interpolation, cv::BORDER_CONSTANT, cv::Scalar::all(0));
    return out;
  };
  const cv::Mat query_mask = c.rotate_queries != 0.0 && !mask.empty() ? rotated(mask, cv::INTER_NEAREST) : mask;
  const bool rotate = c.rotate_queries != 0.0;

  std::vector<FrameDataPtr> frames, query_frames;
  std::vector<BowVector> bows, query_bows;
  std::vector<double> transform_ms;
  double features = 0;
  for (std::size_t i = 0; i < images.size(); ++i) {
    const cv::Mat img = cv::imread(images[i].string(), cv::IMREAD_COLOR);
    if (img.empty()) throw IoError(images[i].string() + ": cannot read the image");
    frames.push_back(builder.build(img, i, static_cast<double>(i), mask));
    const auto t = Clock::now();
    bows.push_back(voc.transform(frames.back()->descriptors));
    transform_ms.push_back(ms_since(t));
    if (rotate && i % static_cast<std::size_t>(c.keyframe_step) != 0) {
      query_frames.push_back(builder.build(rotated(img, cv::INTER_LINEAR), i, static_cast<double>(i), query_mask));
      query_bows.push_back(voc.transform(query_frames.back()->descriptors));
    } else {
      query_frames.push_back(frames.back());
      query_bows.push_back(bows.back());
    }
    features += static_cast<double>(frames.back()->size()) / static_cast<double>(images.size());
  }
  std::printf("transform: median %.3f ms per frame (mean %.0f features, %.0f words per vector)\n", median(transform_ms),
              features, std::accumulate(bows.begin(), bows.end(), 0.0, [](double s, const BowVector& b) {
                          return s + b.size();
                        }) / static_cast<double>(bows.size()));

  // Query time against a database of `synthetic_keyframes` vectors: the frames' own vectors plus
  // vectors of random 60 % subsets of their features (as a keyframe of the same place would hold).
  {
    KeyframeDatabase db(voc.num_words());
    std::mt19937 rng(7);
    for (int id = 0; id < c.synthetic_keyframes; ++id) {
      const std::size_t f = static_cast<std::size_t>(id) % frames.size();
      if (static_cast<std::size_t>(id) < frames.size()) {
        db.add(static_cast<KeyframeId>(id), bows[f]);
        continue;
      }
      const cv::Mat& d = frames[f]->descriptors;
      cv::Mat sub;
      for (int r = 0; r < d.rows; ++r)
        if (rng() % 10 < 6) sub.push_back(d.row(r));
      db.add(static_cast<KeyframeId>(id), voc.transform(sub));
    }
    std::vector<double> query_ms;
    for (const BowVector& b : bows) {
      const auto t = Clock::now();
      const auto r = db.query(b, 10);
      query_ms.push_back(ms_since(t));
    }
    std::printf("query: median %.3f ms with %zu keyframes (top 10)\n", median(query_ms), db.size());
  }

  std::vector<std::size_t> keyframes;
  KeyframeDatabase db(voc.num_words());
  for (std::size_t i = 0; i < frames.size(); i += static_cast<std::size_t>(c.keyframe_step)) {
    keyframes.push_back(i);
    db.add(static_cast<KeyframeId>(i), bows[i]);
  }
  int queries = 0, bow_hits = 0, thumb_hits = 0, bow_none = 0;
  double top_score = 0, second_score = 0;
  for (std::size_t q = 0; q < frames.size(); ++q) {
    if (q % static_cast<std::size_t>(c.keyframe_step) == 0) continue;
    ++queries;
    const auto near = nearest_two(keyframes, q);
    const auto r = db.query(query_bows[q], 2);
    if (r.empty()) {
      ++bow_none;
    } else {
      if (r[0].id == near[0] || r[0].id == near[1]) ++bow_hits;
      top_score += r[0].score;
      if (r.size() > 1) second_score += r[1].score;
    }
    std::size_t best = keyframes.front();
    double best_s = -2.0;
    for (const std::size_t kf : keyframes) {
      const double s = thumbnail_similarity(query_frames[q]->thumbnail, frames[kf]->thumbnail);
      if (s > best_s) {
        best_s = s;
        best = kf;
      }
    }
    if (best == near[0] || best == near[1]) ++thumb_hits;
  }
  std::printf("recognition: %zu keyframes (every %d-th frame), %d queries, rotated by %g deg\n", keyframes.size(),
              c.keyframe_step, queries, c.rotate_queries);
  std::printf(
      "  bag of words: top result among the 2 nearest keyframes in time %d/%d (%.1f %%), no candidate %d; "
      "mean top score %.3f, second %.3f\n",
      bow_hits, queries, 100.0 * bow_hits / std::max(queries, 1), bow_none, top_score / std::max(queries, 1),
      second_score / std::max(queries, 1));
  std::printf("  thumbnail similarity: %d/%d (%.1f %%)\n", thumb_hits, queries,
              100.0 * thumb_hits / std::max(queries, 1));
  return 0;
}

}  // namespace qdslam::vocab
