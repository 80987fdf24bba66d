// qdslam-vocab training: the tracker's own pre-processing and ORB extraction (default configs) on
// every input image, then Vocabulary::train; and --info.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/features/orb_extractor.hpp"
#include "core/image/preprocess.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam::vocab {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// Every n-th row so that about `keep` of `d`'s rows remain, spread over the whole image's features.
cv::Mat thin_rows(const cv::Mat& d, std::size_t keep) {
  if (keep >= static_cast<std::size_t>(d.rows)) return d;
  cv::Mat out(static_cast<int>(keep), d.cols, d.type());
  for (std::size_t i = 0; i < keep; ++i)
    d.row(static_cast<int>(i * static_cast<std::size_t>(d.rows) / keep)).copyTo(out.row(static_cast<int>(i)));
  return out;
}

}  // namespace

int run_train(const TrainCommand& c) {
  VocabularyParams params;
  params.branching = c.branching;
  params.levels = c.levels;
  params.seed = c.seed;
  params.max_iterations = c.max_iterations;
  params.check();

  std::vector<fs::path> images = list_images(c.inputs);
  if (c.max_images > 0 && images.size() > static_cast<std::size_t>(c.max_images)) {
    std::vector<fs::path> picked;
    const std::size_t n = static_cast<std::size_t>(c.max_images);
    for (std::size_t i = 0; i < n; ++i) picked.push_back(images[i * images.size() / n]);
    images = std::move(picked);
  }
  std::printf("extracting ORB features (FeatureConfig defaults) from %zu images\n", images.size());

  const Preprocessor preprocess(PreprocessConfig{});
  const OrbExtractor orb(FeatureConfig{});
  std::vector<cv::Mat> descriptors;
  std::size_t total = 0;
  const auto t0 = Clock::now();
  for (std::size_t i = 0; i < images.size(); ++i) {
    const cv::Mat img = cv::imread(images[i].string(), cv::IMREAD_COLOR);
    if (img.empty()) throw IoError(images[i].string() + ": cannot read the image");
    const PreprocessedFrame p = preprocess.process(img);
    descriptors.push_back(orb.extract(p.gray, p.valid_mask).descriptors);
    total += static_cast<std::size_t>(descriptors.back().rows);
    if ((i + 1) % 50 == 0 || i + 1 == images.size())
      std::printf("  %zu/%zu images, %zu descriptors, %.1f s\n", i + 1, images.size(), total, seconds_since(t0));
    std::fflush(stdout);
  }
  if (total > c.max_descriptors) {
    std::size_t kept = 0;
    for (cv::Mat& d : descriptors) {
      d = thin_rows(d, static_cast<std::size_t>(d.rows) * c.max_descriptors / total);
      kept += static_cast<std::size_t>(d.rows);
    }
    std::printf("thinned to %zu descriptors (--max-descriptors %zu)\n", kept, c.max_descriptors);
    total = kept;
  }

  std::printf("training k=%d L=%d seed=%llu on %zu descriptors\n", c.branching, c.levels,
              static_cast<unsigned long long>(c.seed), total);
  const Vocabulary v = Vocabulary::train(descriptors, params, [](int level, std::size_t nodes, double s) {
    std::printf("  level %d: %zu nodes, %.1f s\n", level, nodes, s);
    std::fflush(stdout);
  });
  v.save(c.output);
  std::printf("wrote %s: %zu words, %zu nodes, %ju bytes\n", c.output.c_str(), v.num_words(), v.num_nodes(),
              static_cast<std::uintmax_t>(fs::file_size(c.output)));
  return 0;
}

int run_info(const std::string& file) {
  const auto t0 = Clock::now();
  const Vocabulary v = Vocabulary::load(file);
  const double ms = seconds_since(t0) * 1e3;
  std::size_t zero = 0;
  double max_w = 0.0;
  for (WordId w = 0; w < v.num_words(); ++w) {
    if (v.word_weight(w) == 0.0f) ++zero;
    max_w = std::max(max_w, static_cast<double>(v.word_weight(w)));
  }
  std::printf(
      "%s\n  branching k: %d\n  levels L: %d\n  words: %zu\n  nodes: %zu\n  file: %ju bytes, loaded in %.2f ms\n"
      "  idf: max %.3f, %zu words with weight 0\n",
      file.c_str(), v.branching(), v.levels(), v.num_words(), v.num_nodes(),
      static_cast<std::uintmax_t>(fs::file_size(file)), ms, max_w, zero);
  return 0;
}

}  // namespace qdslam::vocab
