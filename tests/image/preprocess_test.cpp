// Frame pre-processing on synthetic images with known highlights and fields of view.
#include "core/image/preprocess.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <initializer_list>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

using ::testing::HasSubstr;

// Reddish, textured "tissue" with every pixel clearly saturated (S well above 40).
cv::Mat tissue(int width, int height, unsigned seed = 7) {
  cv::Mat img(height, width, CV_8UC3);
  cv::RNG rng(seed);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const double shade = 0.8 + 0.2 * std::sin(x * 0.05) * std::cos(y * 0.07);
      const int n = rng.uniform(-6, 7);
      img.at<cv::Vec3b>(y, x) =
          cv::Vec3b(cv::saturate_cast<uchar>(60 * shade + n), cv::saturate_cast<uchar>(75 * shade + n),
                    cv::saturate_cast<uchar>(190 * shade + n));
    }
  }
  return img;
}

double distance(int x, int y, cv::Point2d c) { return std::hypot(x - c.x, y - c.y); }

double iou(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero(a & b);
  const double uni = cv::countNonZero(a | b);
  return uni > 0 ? inter / uni : 1.0;
}

// A circular view of radius `radius` on black, as seen through an endoscope.
cv::Mat endoscope_frame(int width, int height, cv::Point2d centre, double radius) {
  cv::Mat img = tissue(width, height);
  cv::RNG rng(3);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      if (distance(x, y, centre) > radius) {
        const auto n = static_cast<uchar>(rng.uniform(0, 9));  // sensor noise in the black border
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(n, n, n);
      }
    }
  }
  return img;
}

cv::Mat disc_mask(cv::Size size, cv::Point2d centre, double radius) {
  cv::Mat m(size, CV_8UC1);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) m.at<uchar>(y, x) = distance(x, y, centre) <= radius ? 255 : 0;
  }
  return m;
}

TEST(Preprocess, SpecularMaskCoversHighlightsAndTheirDilationOnly) {
  PreprocessConfig cfg;  // paper defaults: S <= 40, V >= 220, dilation 5 px
  cfg.fov_mask = false;
  cv::Mat img = tissue(320, 240);
  const std::vector<cv::Point> centres = {{60, 60}, {250, 80}, {150, 190}};
  const int r = 9;
  cv::circle(img, centres[0], r, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::circle(img, centres[1], r, cv::Scalar(236, 240, 252), cv::FILLED);  // slightly pink: S = 16
  cv::circle(img, centres[2], r, cv::Scalar(230, 230, 230), cv::FILLED);
  // Bright but saturated red: V = 255, S = 235, not a highlight.
  cv::rectangle(img, cv::Rect(120, 40, 50, 40), cv::Scalar(20, 20, 255), cv::FILLED);

  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  ASSERT_EQ(f.specular_mask.type(), CV_8UC1);
  ASSERT_EQ(f.specular_mask.size(), img.size());
  const double reach = r + cfg.specular_dilation_px;
  int far_flagged = 0, near_missed = 0;
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      double d = 1e9;
      for (const auto& c : centres) d = std::min(d, distance(x, y, c));
      const uchar m = f.specular_mask.at<uchar>(y, x);
      if (d <= reach - 1.0 && m != 255) ++near_missed;
      if (d > reach + 1.0 && m != 0) ++far_flagged;
    }
  }
  EXPECT_EQ(near_missed, 0) << "highlight or its dilation ring not covered";
  EXPECT_EQ(far_flagged, 0) << "mask reaches beyond the dilated highlights";
  EXPECT_EQ(cv::countNonZero(f.specular_mask(cv::Rect(125, 45, 40, 30))), 0) << "saturated red marked specular";
  // Without a field-of-view mask the valid mask is the complement of the specular one.
  EXPECT_EQ(cv::countNonZero(f.fov_mask), img.rows * img.cols);
  EXPECT_EQ(cv::countNonZero(f.valid_mask ^ ~f.specular_mask), 0);
}

// The densifier's mask grows a sparkle by the halo (2 px by default) and a broad highlight by
// about four times it, while the features' mask keeps its fixed margin; without highlights both
// masks are the field of view's buffer.
TEST(Preprocess, DenseMaskGrowsEachHighlightByItsHalo) {
  cv::Mat image(200, 300, CV_8UC3, cv::Scalar(60, 90, 160));
  image(cv::Rect(50, 50, 2, 2)).setTo(cv::Scalar(250, 250, 250));  // a sparkle
  cv::circle(image, {200, 100}, 10, cv::Scalar(250, 250, 250), cv::FILLED);  // a broad highlight, r 10
  const Preprocessor pre(PreprocessConfig{});
  const PreprocessedFrame f = pre.process(image);
  auto masked = [](const cv::Mat& valid, int x, int y) { return valid.at<std::uint8_t>(y, x) == 0; };
  // Sparkle: 2 px halo in the dense mask, 5 px in the features' mask.
  EXPECT_TRUE(masked(f.dense_valid_mask, 53, 51));
  EXPECT_FALSE(masked(f.dense_valid_mask, 55, 51));
  EXPECT_TRUE(masked(f.valid_mask, 55, 51));
  // Broad highlight (radius 10): grown by about 4 x the halo, beyond the features' fixed 5.
  EXPECT_TRUE(masked(f.dense_valid_mask, 216, 100));
  EXPECT_FALSE(masked(f.dense_valid_mask, 223, 100));
  EXPECT_FALSE(masked(f.valid_mask, 216, 100));
  EXPECT_FALSE(masked(f.dense_valid_mask, 150, 150));
  const PreprocessedFrame plain = pre.process(cv::Mat(200, 300, CV_8UC3, cv::Scalar(60, 90, 160)));
  EXPECT_EQ(plain.dense_valid_mask.data, plain.valid_mask.data);
}

// A grey metallic shaft across pink tissue is masked out of both masks, grown by its rim; a grey
// fleck below instrument_min_area, a grey image (no saturation to tell metal from tissue) and the
// switch off give no instrument mask.
TEST(Preprocess, InstrumentsAreMaskedOutOfFeaturesAndDensification) {
  cv::Mat image(240, 320, CV_8UC3, cv::Scalar(90, 110, 190));  // BGR: pink tissue, saturation ~135
  cv::line(image, {0, 200}, {200, 120}, cv::Scalar(128, 130, 132), 24);  // grey shaft
  image(cv::Rect(280, 20, 6, 6)).setTo(cv::Scalar(120, 120, 120));      // a grey fleck, 36 px
  const Preprocessor pre(PreprocessConfig{});
  const PreprocessedFrame f = pre.process(image);
  ASSERT_FALSE(f.instrument_mask.empty());
  auto masked = [](const cv::Mat& m, int x, int y) { return m.at<std::uint8_t>(y, x) == 0; };
  EXPECT_TRUE(masked(f.valid_mask, 100, 160));        // on the shaft
  EXPECT_TRUE(masked(f.dense_valid_mask, 100, 160));
  EXPECT_TRUE(masked(f.dense_valid_mask, 100, 174));  // its rim (half-width 12 + rim)
  EXPECT_FALSE(masked(f.dense_valid_mask, 100, 190));
  EXPECT_FALSE(masked(f.dense_valid_mask, 282, 22));  // the fleck is too small
  EXPECT_FALSE(masked(f.dense_valid_mask, 250, 40));  // tissue
  // The specular mask holds highlights only, also when the frame has some beside an instrument.
  cv::Mat lit = image.clone();
  lit(cv::Rect(250, 180, 4, 4)).setTo(cv::Scalar(250, 250, 250));
  const PreprocessedFrame g = pre.process(lit);
  EXPECT_EQ(g.specular_mask.at<std::uint8_t>(160, 100), 0);
  EXPECT_NE(g.specular_mask.at<std::uint8_t>(181, 251), 0);
  EXPECT_TRUE(masked(g.valid_mask, 100, 160));
  EXPECT_TRUE(masked(g.dense_valid_mask, 100, 160));
  EXPECT_TRUE(masked(g.dense_valid_mask, 251, 181));
  PreprocessConfig off;
  off.instrument_mask = false;
  EXPECT_TRUE(Preprocessor(off).process(image).instrument_mask.empty());
  cv::Mat grey;
  cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  EXPECT_TRUE(pre.process(grey).instrument_mask.empty());
  EXPECT_TRUE(instrument_mask(cv::Mat(240, 320, CV_8UC3, cv::Scalar(90, 110, 190)), 15, 0.01, 3).empty());
}

// A thin tip tinted by the tissue (saturation ~35, above the strict 15) is masked when it joins a
// grey shaft (hysteresis), not without the growth; a tinted patch apart from the shaft stays
// tissue; and under haze (the tissue itself desaturated) the instrument does not grow over it.
// Only densification's mask grows.
TEST(Preprocess, InstrumentTipsTintedByTheTissueJoinTheirShaft) {
  cv::Mat image(240, 320, CV_8UC3, cv::Scalar(90, 110, 190));            // pink tissue, saturation ~135
  cv::line(image, {0, 200}, {150, 140}, cv::Scalar(128, 130, 132), 24);  // grey shaft
  const cv::Scalar tinted(100, 105, 116);                                // saturation 35
  cv::line(image, {150, 140}, {210, 116}, tinted, 10);                   // the tip, thinner
  image(cv::Rect(260, 30, 30, 30)).setTo(tinted);                        // a tinted patch of tissue
  auto masked = [](const cv::Mat& m, int x, int y) { return !m.empty() && m.at<std::uint8_t>(y, x) != 0; };
  const PreprocessConfig defaults;
  ASSERT_GT(defaults.instrument_grow_saturation, 35);
  const InstrumentMasks im = instrument_masks(image, 15, 0.01, 3, defaults.instrument_grow_saturation);
  const cv::Mat m = im.grown();
  EXPECT_TRUE(masked(m, 80, 168));   // shaft
  EXPECT_TRUE(masked(m, 190, 124));  // tip
  EXPECT_FALSE(masked(m, 275, 45));  // the patch
  EXPECT_FALSE(masked(m, 250, 200));
  EXPECT_FALSE(masked(instrument_mask(image, 15, 0.01, 3), 190, 124));
  EXPECT_FALSE(masked(instrument_masks(image, 15, 0.01, 3, 0).grown(), 190, 124));
  // The coarse grid (one pixel per 4 x 4 cell) holds the tip too, the patch not.
  ASSERT_EQ(im.coarse.size(), cv::Size(80, 60));
  EXPECT_TRUE(masked(im.coarse, 190 / 4, 124 / 4));
  EXPECT_FALSE(masked(im.coarse, 275 / 4, 45 / 4));
  // In the pre-processor: densification's mask grows, the features' does not.
  const PreprocessedFrame f = Preprocessor(defaults).process(image);
  EXPECT_TRUE(masked(f.instrument_coarse, 190 / 4, 124 / 4));
  EXPECT_EQ(f.dense_valid_mask.at<std::uint8_t>(124, 190), 0);
  EXPECT_EQ(cv::countNonZero(~f.dense_valid_mask & m & f.fov_mask), cv::countNonZero(m & f.fov_mask));
  EXPECT_FALSE(masked(f.instrument_mask, 190, 124));
  EXPECT_NE(f.valid_mask.at<std::uint8_t>(124, 190), 0);
  EXPECT_TRUE(masked(f.instrument_mask, 80, 168));
  // Haze: tissue at saturation ~40, the tinted tip as desaturated as the tissue around it.
  cv::Mat hazy(240, 320, CV_8UC3, cv::Scalar(150, 155, 175));
  cv::line(hazy, {0, 200}, {150, 140}, cv::Scalar(150, 151, 152), 24);
  cv::line(hazy, {150, 140}, {210, 116}, tinted, 10);
  const cv::Mat h = instrument_masks(hazy, 15, 0.01, 3, defaults.instrument_grow_saturation).grown();
  EXPECT_TRUE(masked(h, 80, 168));
  EXPECT_FALSE(masked(h, 250, 200));
  EXPECT_FALSE(masked(h, 190, 124));
}

// dilate_in_place gives cv::dilate's result on sparse and dense random masks, odd sizes, for discs
// of radius 1 to 8, rectangles, a kernel with an empty row and one that is not runs (the fallback),
// and on a view, which is dilated as an image of its own (nothing outside it counts).
TEST(Preprocess, DilationByRowRunsIsOpenCvs) {
  cv::RNG rng(5);
  auto reference = [](const cv::Mat& image, const cv::Mat& kernel) {
    cv::Mat own = image.clone(), out;
    cv::dilate(own, out, kernel);
    return out;
  };
  std::vector<cv::Mat> kernels;
  for (int r = 1; r <= 8; ++r)
    kernels.push_back(cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1)));
  kernels.push_back(cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 3)));
  kernels.push_back(cv::getStructuringElement(cv::MORPH_RECT, cv::Size(1, 5)));
  cv::Mat gap = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  gap.row(1).setTo(0);  // an empty row
  kernels.push_back(gap);
  kernels.push_back(cv::getStructuringElement(cv::MORPH_CROSS, cv::Size(5, 5)));  // runs: the middle row
  cv::Mat ring = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  ring.at<std::uint8_t>(2, 2) = 0;  // the middle row is two runs: the fallback
  kernels.push_back(ring);
  for (const cv::Size size : {cv::Size(37, 23), cv::Size(160, 90), cv::Size(17, 5)}) {
    for (const double density : {0.002, 0.05, 0.5}) {
      cv::Mat u(size, CV_32F);
      rng.fill(u, cv::RNG::UNIFORM, 0.0, 1.0);
      cv::Mat image(size, CV_8UC1);
      for (int y = 0; y < size.height; ++y)
        for (int x = 0; x < size.width; ++x)
          image.at<std::uint8_t>(y, x) =
              u.at<float>(y, x) < density ? static_cast<std::uint8_t>(50 + (x * 7 + y * 13) % 206) : 0;
      for (std::size_t k = 0; k < kernels.size(); ++k) {
        cv::Mat mine = image.clone();
        dilate_in_place(mine, kernels[k]);
        EXPECT_EQ(cv::countNonZero(mine != reference(image, kernels[k])), 0)
            << size << " density " << density << " kernel " << k;
      }
    }
  }
  // A view: its own image, the pixels around it left as they were.
  cv::Mat big(60, 80, CV_8UC1, cv::Scalar(0));
  big.at<std::uint8_t>(10, 10) = 255;  // outside the view, next to it
  big.at<std::uint8_t>(30, 40) = 200;  // inside
  const cv::Mat before = big.clone();
  const cv::Rect inner(12, 12, 50, 40);
  cv::Mat view = big(inner);
  const cv::Mat expected = reference(before(inner), kernels[2]);
  dilate_in_place(view, kernels[2]);
  EXPECT_EQ(cv::countNonZero(big(inner) != expected), 0);
  EXPECT_EQ(big.at<std::uint8_t>(12, 12), 0) << "nothing outside the view counts";
  cv::Mat outside = big.clone();
  before(inner).copyTo(outside(inner));
  EXPECT_EQ(cv::countNonZero(outside != before), 0) << "only the view changed";
  cv::Mat wrong(4, 4, CV_16UC1);
  EXPECT_THROW(dilate_in_place(wrong, kernels[0]), InputError);
  cv::Mat ok(4, 4, CV_8UC1, cv::Scalar(0));
  EXPECT_THROW(dilate_in_place(ok, cv::Mat(4, 4, CV_8UC1, cv::Scalar(1))), InputError);
}

// Tracking's pre-processing leaves the densification's masks out, and densification_masks() makes
// them later from the image and the view: the same masks as at once, for a colour frame with
// highlights, an instrument with a tinted tip and a dark rim, its BGRA form and a grey one; a
// narrower view narrows them; a view of another size is refused, naming the sizes.
TEST(Preprocess, DensificationMasksMadeLaterAreTheOnesMadeAtOnce) {
  cv::Mat image(240, 320, CV_8UC3, cv::Scalar(90, 110, 190));
  cv::line(image, {0, 200}, {150, 140}, cv::Scalar(128, 130, 132), 24);      // grey shaft
  cv::line(image, {150, 140}, {210, 116}, cv::Scalar(100, 105, 116), 10);    // its tinted tip
  image(cv::Rect(250, 40, 2, 2)).setTo(cv::Scalar(250, 250, 250));           // a sparkle
  cv::circle(image, {260, 180}, 10, cv::Scalar(250, 250, 250), cv::FILLED);  // a broad highlight
  image(cv::Rect(0, 0, 320, 10)).setTo(cv::Scalar(0, 0, 0));                 // the scope's dark rim
  cv::Mat bgra, grey;
  cv::cvtColor(image, bgra, cv::COLOR_BGR2BGRA);
  cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  const Preprocessor pre(PreprocessConfig{});
  auto same = [](const cv::Mat& a, const cv::Mat& b) {
    return a.size() == b.size() && a.type() == b.type() && (a.empty() || cv::countNonZero(a != b) == 0);
  };
  for (const cv::Mat& input : {image, bgra, grey}) {
    SCOPED_TRACE(input.channels());
    const PreprocessedFrame all = pre.process(input);
    const PreprocessedFrame tracking = pre.process(input, PreprocessParts::kTracking);
    EXPECT_TRUE(tracking.dense_valid_mask.empty());
    EXPECT_TRUE(tracking.instrument_coarse.empty());
    EXPECT_TRUE(same(tracking.valid_mask, all.valid_mask));
    EXPECT_TRUE(same(tracking.specular_mask, all.specular_mask));
    EXPECT_TRUE(same(tracking.instrument_mask, all.instrument_mask));
    EXPECT_TRUE(same(tracking.gray, all.gray));
    const DensificationMasks later = pre.densification_masks(input, tracking.fov_mask);
    EXPECT_TRUE(same(later.valid, all.dense_valid_mask));
    EXPECT_TRUE(same(later.instrument_coarse, all.instrument_coarse));
    // The rim, both highlights and (in colour) the instrument are out; tissue is in.
    EXPECT_EQ(later.valid.at<std::uint8_t>(5, 100), 0);
    EXPECT_EQ(later.valid.at<std::uint8_t>(41, 251), 0);
    EXPECT_EQ(later.valid.at<std::uint8_t>(180, 260), 0);
    EXPECT_NE(later.valid.at<std::uint8_t>(60, 120), 0);
    EXPECT_EQ(later.valid.at<std::uint8_t>(124, 190) == 0, input.channels() != 1);  // the grown tip
    cv::Mat left(240, 320, CV_8UC1, cv::Scalar(0));
    left(cv::Rect(0, 0, 160, 240)).setTo(255);
    const cv::Mat narrowed = left & tracking.fov_mask;
    EXPECT_TRUE(same(pre.densification_masks(input, narrowed).valid, all.dense_valid_mask & left));
  }
  try {
    pre.densification_masks(image, cv::Mat(120, 160, CV_8UC1, cv::Scalar(255)));
    ADD_FAILURE() << "a view of another size was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("view mask must be CV_8UC1 320x240"), std::string::npos) << e.what();
  }
}

// A frame that is all highlight (the scope against a wet surface, a flash) leaves nothing usable
// to features or densification, and nothing is taken for an instrument: no crash, empty masks.
TEST(Preprocess, AllHighlightFrameLeavesNothingUsable) {
  const cv::Mat white(120, 160, CV_8UC3, cv::Scalar(255, 255, 255));
  const PreprocessedFrame f = Preprocessor(PreprocessConfig{}).process(white);
  EXPECT_EQ(cv::countNonZero(f.valid_mask), 0);
  EXPECT_EQ(cv::countNonZero(f.dense_valid_mask), 0);
  EXPECT_TRUE(f.instrument_mask.empty());
}

TEST(Preprocess, SpecularThresholdsAreInclusive) {
  PreprocessConfig cfg;
  cfg.fov_mask = false;
  cfg.specular_dilation_px = 0;
  cv::Mat img(1, 4, CV_8UC3);
  img.at<cv::Vec3b>(0, 0) = cv::Vec3b(220, 220, 220);  // S = 0, V = 220: on the value threshold
  img.at<cv::Vec3b>(0, 1) = cv::Vec3b(219, 219, 219);  // V = 219: too dark
  img.at<cv::Vec3b>(0, 2) = cv::Vec3b(215, 255, 255);  // S = round(255 * 40 / 255) = 40: on the threshold
  img.at<cv::Vec3b>(0, 3) = cv::Vec3b(214, 255, 255);  // S = 41
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(f.specular_mask.at<uchar>(0, 0), 255);
  EXPECT_EQ(f.specular_mask.at<uchar>(0, 1), 0);
  EXPECT_EQ(f.specular_mask.at<uchar>(0, 2), 255);
  EXPECT_EQ(f.specular_mask.at<uchar>(0, 3), 0);
  EXPECT_EQ(cv::countNonZero(specular_highlights(img, 40, 220) ^ f.specular_mask), 0);
}

// The pre-processor's specular mask (undilated) equals OpenCV's HSV rule on `img` for every pair
// of thresholds given.
void expect_specular_mask_equals_hsv_rule(const cv::Mat& img, std::initializer_list<int> s_maxes,
                                          std::initializer_list<int> v_mins) {
  PreprocessConfig cfg;
  cfg.fov_mask = false;
  cfg.specular_dilation_px = 0;
  for (int s_max : s_maxes) {
    for (int v_min : v_mins) {
      cfg.specular_max_saturation = s_max;
      cfg.specular_min_value = v_min;
      const PreprocessedFrame f = Preprocessor(cfg).process(img);
      EXPECT_EQ(cv::countNonZero(specular_highlights(img, s_max, v_min) ^ f.specular_mask), 0)
          << "S <= " << s_max << ", V >= " << v_min;
    }
  }
}

// The fused single-pass threshold must agree with OpenCV's HSV conversion on every colour.
TEST(Preprocess, FastSpecularTestEqualsHsvReference) {
  cv::Mat img(512, 512, CV_8UC3);
  cv::randu(img, 0, 256);
  img(cv::Rect(0, 0, 512, 256)) += cv::Scalar(150, 150, 150);  // many bright, weakly saturated pixels
  expect_specular_mask_equals_hsv_rule(img, {0, 17, 40, 128, 255}, {0, 200, 220, 255});
}

// The test depends on a pixel's largest and smallest channel only: every such pair, in all three
// channel orders, on rows of 257 pixels (so both the vector loop and its scalar tail see them).
TEST(Preprocess, SpecularTestIsExactForEveryValueAndMinimum) {
  std::vector<cv::Vec3b> colours;
  for (int hi = 0; hi < 256; ++hi) {
    for (int lo = 0; lo <= hi; ++lo) {
      const auto h = static_cast<uchar>(hi), l = static_cast<uchar>(lo), m = static_cast<uchar>((hi + lo) / 2);
      colours.push_back({l, m, h});
      colours.push_back({h, l, m});
      colours.push_back({m, h, l});
    }
  }
  const int cols = 257;
  cv::Mat img(static_cast<int>((colours.size() + cols - 1) / cols), cols, CV_8UC3, cv::Scalar(0, 0, 0));
  for (std::size_t i = 0; i < colours.size(); ++i) img.at<cv::Vec3b>(static_cast<int>(i / cols), static_cast<int>(i % cols)) = colours[i];
  expect_specular_mask_equals_hsv_rule(img, {0, 1, 39, 40, 41, 128, 254, 255}, {0, 1, 220, 255});
}

TEST(Preprocess, GreenBlueMonochromeIsExact) {
  PreprocessConfig cfg;
  cfg.fov_mask = false;
  cv::Mat img = tissue(67, 48);  // not a multiple of the vector width: the row tails too
  img.at<cv::Vec3b>(10, 20) = cv::Vec3b(101, 50, 7);
  img.at<cv::Vec3b>(13, 66) = cv::Vec3b(9, 12, 200);  // in a row's scalar tail: (9 + 12) / 2 = 10.5 -> 11   // (101 + 50) / 2 = 75.5 -> 76
  img.at<cv::Vec3b>(11, 20) = cv::Vec3b(255, 254, 0);  // 254.5 -> 255
  img.at<cv::Vec3b>(12, 20) = cv::Vec3b(0, 0, 255);    // red does not count
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  ASSERT_EQ(f.gray.type(), CV_8UC1);
  EXPECT_EQ(f.gray.at<uchar>(10, 20), 76);
  EXPECT_EQ(f.gray.at<uchar>(11, 20), 255);
  EXPECT_EQ(f.gray.at<uchar>(12, 20), 0);
  EXPECT_EQ(f.gray.at<uchar>(13, 66), 11);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const auto p = img.at<cv::Vec3b>(y, x);
      ASSERT_EQ(f.gray.at<uchar>(y, x), (p[0] + p[1] + 1) / 2) << "at " << x << "," << y;
    }
  }
}

TEST(Preprocess, BgrGrayIsOpenCvLuma) {
  PreprocessConfig cfg;
  cfg.monochrome = "bgr_gray";
  const cv::Mat img = tissue(64, 48);
  cv::Mat expected;
  cv::cvtColor(img, expected, cv::COLOR_BGR2GRAY);
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(cv::norm(f.gray, expected, cv::NORM_INF), 0.0);
}

TEST(Preprocess, CircularFieldOfViewMatchesTheDisc) {
  const PreprocessConfig cfg;  // dark threshold 12, erosion 8 px
  const cv::Point2d centre(322.3, 236.8);
  const double radius = 200.0;
  cv::Mat img = endoscope_frame(640, 480, centre, radius);
  // A bright blob and an overlay box in the black border (both large enough to survive the
  // erosion) must not count as field of view.
  cv::circle(img, cv::Point(40, 40), 18, cv::Scalar(200, 200, 200), cv::FILLED);
  cv::rectangle(img, cv::Rect(520, 435, 110, 40), cv::Scalar(90, 90, 90), cv::FILLED);
  cv::putText(img, "ENDO 1", cv::Point(528, 463), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(255, 255, 255), 2);

  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  const cv::Mat expected = disc_mask(img.size(), centre, radius - cfg.fov_erosion_px);
  const double overlap = iou(f.fov_mask, expected);
  EXPECT_GT(overlap, 0.97) << "IoU " << overlap;
  EXPECT_EQ(cv::countNonZero(f.fov_mask & ~disc_mask(img.size(), centre, radius)), 0) << "mask outside the view";
  EXPECT_EQ(cv::countNonZero(f.fov_mask(cv::Rect(500, 430, 140, 50))), 0) << "overlay box is in the mask";
  EXPECT_EQ(cv::countNonZero(f.fov_mask(cv::Rect(0, 0, 80, 80))), 0) << "border blob is in the mask";
  // valid = fov & ~specular
  EXPECT_EQ(cv::countNonZero(f.valid_mask ^ (f.fov_mask & ~f.specular_mask)), 0);
}

TEST(Preprocess, DarkTissueInsideTheViewStaysInside) {
  PreprocessConfig cfg;
  const cv::Point2d centre(320, 240);
  cv::Mat img = endoscope_frame(640, 480, centre, 200.0);
  cv::circle(img, cv::Point(300, 220), 40, cv::Scalar(0, 0, 0), cv::FILLED);  // a dark cavity
  cv::circle(img, cv::Point(400, 300), 6, cv::Scalar(3, 2, 4), cv::FILLED);
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(cv::countNonZero(f.fov_mask(cv::Rect(270, 190, 60, 60))), 60 * 60);
  EXPECT_EQ(f.fov_mask.at<uchar>(300, 400), 255);
  EXPECT_GT(iou(f.fov_mask, disc_mask(img.size(), centre, 200.0 - cfg.fov_erosion_px)), 0.97);
}

TEST(Preprocess, FieldOfViewClippedByTheImageBorder) {
  // A view wider than the sensor: the mask is not eroded along the image border.
  PreprocessConfig cfg;
  const cv::Point2d centre(320, 240);
  const cv::Mat img = endoscope_frame(640, 480, centre, 300.0);
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(f.fov_mask.at<uchar>(0, 320), 255);
  EXPECT_EQ(f.fov_mask.at<uchar>(479, 320), 255);
  EXPECT_EQ(f.fov_mask.at<uchar>(0, 0), 0);
  EXPECT_GT(iou(f.fov_mask, disc_mask(img.size(), centre, 300.0 - cfg.fov_erosion_px)), 0.97);
}

TEST(Preprocess, AllBlackFrameHasAnEmptyFieldOfView) {
  const cv::Mat black(120, 160, CV_8UC3, cv::Scalar(0, 0, 0));
  const PreprocessedFrame f = Preprocessor(PreprocessConfig{}).process(black);
  EXPECT_EQ(f.fov_mask.size(), black.size());
  EXPECT_EQ(cv::countNonZero(f.fov_mask), 0);
  EXPECT_EQ(cv::countNonZero(f.valid_mask), 0);
  EXPECT_EQ(cv::countNonZero(f.specular_mask), 0);
  EXPECT_EQ(cv::countNonZero(f.gray), 0);
}

// The shortcuts for frames without dark or highlight pixels give what the full path gives: a frame
// with no pixel at or below the dark threshold is all in view; one dark pixel takes the full path
// (the largest bright region then has the pixel as a hole, filled again); a highlight still masks.
TEST(Preprocess, BrightFramesWithoutHighlightsKeepTheWholeView) {
  const PreprocessConfig cfg;
  cv::Mat img = tissue(160, 120);
  PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(cv::countNonZero(f.fov_mask), 160 * 120);
  EXPECT_EQ(cv::countNonZero(f.valid_mask), 160 * 120);
  EXPECT_EQ(cv::countNonZero(f.specular_mask), 0);

  img.at<cv::Vec3b>(60, 80) = cv::Vec3b(2, 3, 4);  // one dark pixel inside the view
  f = Preprocessor(cfg).process(img);
  EXPECT_EQ(cv::countNonZero(f.fov_mask), 160 * 120);

  img.at<cv::Vec3b>(0, 0) = cv::Vec3b(1, 1, 1);  // one in the corner: eroded around it
  f = Preprocessor(cfg).process(img);
  EXPECT_EQ(f.fov_mask.at<uchar>(0, 0), 0);
  EXPECT_EQ(f.fov_mask.at<uchar>(119, 159), 255);

  cv::Mat lit = tissue(160, 120);
  cv::circle(lit, cv::Point(40, 40), 4, cv::Scalar(250, 250, 250), cv::FILLED);
  f = Preprocessor(cfg).process(lit);
  EXPECT_EQ(cv::countNonZero(f.fov_mask), 160 * 120);
  EXPECT_EQ(f.valid_mask.at<uchar>(40, 40), 0);
  EXPECT_EQ(cv::countNonZero(f.valid_mask ^ (f.fov_mask & ~f.specular_mask)), 0);
}

// The dilation is computed only around the highlights' bounding box: the same mask as a dilation
// of the whole frame, for highlights far apart and touching the image border.
TEST(Preprocess, SpecularDilationAroundTheHighlightsEqualsTheFullDilation) {
  const PreprocessConfig cfg;
  cv::Mat img = tissue(200, 150);
  cv::circle(img, cv::Point(2, 3), 3, cv::Scalar(252, 252, 252), cv::FILLED);
  cv::circle(img, cv::Point(150, 100), 4, cv::Scalar(250, 251, 250), cv::FILLED);
  cv::rectangle(img, cv::Rect(196, 60, 4, 5), cv::Scalar(255, 255, 255), cv::FILLED);
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  cv::Mat expected;
  const int r = cfg.specular_dilation_px;
  cv::dilate(specular_highlights(img, cfg.specular_max_saturation, cfg.specular_min_value), expected,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1)));
  EXPECT_EQ(cv::countNonZero(f.specular_mask ^ expected), 0);
  EXPECT_GT(cv::countNonZero(f.specular_mask), 3 * 20);
  EXPECT_EQ(cv::countNonZero(f.valid_mask ^ (f.fov_mask & ~f.specular_mask)), 0);
}

TEST(Preprocess, FieldOfViewMaskCanBeDisabled) {
  PreprocessConfig cfg;
  cfg.fov_mask = false;
  const cv::Mat img = endoscope_frame(320, 240, {160, 120}, 80.0);
  const PreprocessedFrame f = Preprocessor(cfg).process(img);
  EXPECT_EQ(cv::countNonZero(f.fov_mask), 320 * 240);
}

TEST(Preprocess, GrayscaleInput) {
  PreprocessConfig cfg;
  cv::Mat gray(240, 320, CV_8UC1, cv::Scalar(0));
  cv::circle(gray, cv::Point(160, 120), 100, cv::Scalar(120), cv::FILLED);
  cv::circle(gray, cv::Point(150, 110), 6, cv::Scalar(240), cv::FILLED);  // highlight
  const PreprocessedFrame f = Preprocessor(cfg).process(gray);
  EXPECT_EQ(cv::norm(f.gray, gray, cv::NORM_INF), 0.0);
  EXPECT_NE(f.gray.data, gray.data) << "output must not alias the caller's buffer";

  cv::Mat expected_spec = gray >= cfg.specular_min_value;
  cv::dilate(expected_spec, expected_spec,
             cv::getStructuringElement(cv::MORPH_ELLIPSE,
                                       cv::Size(2 * cfg.specular_dilation_px + 1, 2 * cfg.specular_dilation_px + 1)));
  EXPECT_EQ(cv::countNonZero(f.specular_mask ^ expected_spec), 0);
  EXPECT_EQ(f.specular_mask.at<uchar>(110, 150 + 6 + cfg.specular_dilation_px - 1), 255);
  EXPECT_GT(iou(f.fov_mask, disc_mask(gray.size(), {160, 120}, 100.0 - cfg.fov_erosion_px)), 0.97);
}

TEST(Preprocess, BgraInputIgnoresAlpha) {
  const PreprocessConfig cfg;
  cv::Mat bgr = endoscope_frame(320, 240, {160, 120}, 90.0);
  cv::circle(bgr, cv::Point(150, 110), 6, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::Mat bgra;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  cv::Mat alpha(bgr.size(), CV_8UC1);
  cv::randu(alpha, 0, 256);
  cv::insertChannel(alpha, bgra, 3);
  const Preprocessor p(cfg);
  const PreprocessedFrame a = p.process(bgr);
  const PreprocessedFrame b = p.process(bgra);
  EXPECT_EQ(cv::norm(a.gray, b.gray, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(a.specular_mask ^ b.specular_mask), 0);
  EXPECT_EQ(cv::countNonZero(a.fov_mask ^ b.fov_mask), 0);
  EXPECT_GT(cv::countNonZero(b.specular_mask), 0);
}

void expect_input_error(const cv::Mat& img, const std::string& needle) {
  try {
    Preprocessor(PreprocessConfig{}).process(img);
    ADD_FAILURE() << "accepted a bad image; expected an error mentioning " << needle;
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr(needle));
  }
}

TEST(Preprocess, BadInputIsRejectedSayingWhatWasReceived) {
  expect_input_error(cv::Mat(), "empty");
  expect_input_error(cv::Mat(10, 10, CV_16UC3, cv::Scalar(0)), "16UC3");
  expect_input_error(cv::Mat(10, 10, CV_32FC1, cv::Scalar(0)), "32FC1");
  expect_input_error(cv::Mat(10, 10, CV_8UC2, cv::Scalar(0)), "8UC2");
}

TEST(Preprocess, InvalidConfigIsRejected) {
  PreprocessConfig cfg;
  cfg.monochrome = "luma";
  EXPECT_THROW(Preprocessor{cfg}, ConfigError);
  cfg = PreprocessConfig{};
  cfg.specular_dilation_px = -1;
  EXPECT_THROW(Preprocessor{cfg}, ConfigError);
}

TEST(Preprocess, BuildingBlocksRejectWrongTypes) {
  EXPECT_THROW(green_blue_gray(cv::Mat(4, 4, CV_8UC1)), InputError);
  EXPECT_THROW(specular_highlights(cv::Mat(), 40, 220), InputError);
  EXPECT_THROW(field_of_view_mask(cv::Mat(4, 4, CV_8UC3), 12, 0), InputError);
}

// The tiled morphology equals OpenCV's on masks of large regions (where it skips most tiles), on
// noise (where it skips none), on uniform images and at sizes that are not whole tiles, for
// kernels reaching less and more than a tile.
TEST(MorphologyNearEdges, EqualsOpenCvErosionAndDilation) {
  cv::RNG rng(7);
  auto masks = [&](int w, int h) {
    std::vector<cv::Mat> out;
    cv::Mat disc_view(h, w, CV_8UC1, cv::Scalar(0));
    cv::circle(disc_view, {w / 2, h / 2}, std::max(0, std::min(w, h) / 2 - 3), cv::Scalar(255), cv::FILLED);
    out.push_back(disc_view);
    cv::Mat blobs(h, w, CV_8UC1, cv::Scalar(0));
    for (int i = 0; i < 12; ++i)
      cv::circle(blobs, {rng.uniform(0, w), rng.uniform(0, h)}, rng.uniform(2, 60), cv::Scalar(255), cv::FILLED);
    out.push_back(blobs);
    cv::Mat noise(h, w, CV_8UC1);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
    out.push_back(noise);
    out.emplace_back(h, w, CV_8UC1, cv::Scalar(255));
    out.emplace_back(h, w, CV_8UC1, cv::Scalar(0));
    return out;
  };
  int changed = 0;
  for (const cv::Size size : {cv::Size(320, 240), cv::Size(333, 197), cv::Size(20, 45), cv::Size(1, 1)}) {
    for (const cv::Mat& mask : masks(size.width, size.height)) {
      for (int radius : {1, 3, 8, 40}) {
        const cv::Mat k = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
        for (int op : {cv::MORPH_ERODE, cv::MORPH_DILATE}) {
          cv::Mat expected;
          cv::morphologyEx(mask, expected, op, k);
          const cv::Mat got = morphology_near_edges(mask, op, k);
          ASSERT_EQ(got.size(), mask.size());
          ASSERT_EQ(cv::countNonZero(got != expected), 0)
              << size << " radius " << radius << (op == cv::MORPH_ERODE ? " erosion" : " dilation");
          if (cv::countNonZero(got != mask) > 0) ++changed;
        }
      }
    }
  }
  EXPECT_GT(changed, 0);  // the cases change their masks: the comparison is not of copies
  const cv::Mat rect = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 3));
  const cv::Mat view = masks(200, 150)[1];
  cv::Mat expected;
  cv::erode(view, expected, rect);
  EXPECT_EQ(cv::countNonZero(morphology_near_edges(view, cv::MORPH_ERODE, rect) != expected), 0);
  // A view is filtered as an image of its own: the pixels around it are not read.
  const cv::Mat inner = view(cv::Rect(30, 20, 120, 90));
  const cv::Mat disc5 = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(11, 11));
  cv::erode(inner.clone(), expected, disc5);
  EXPECT_EQ(cv::countNonZero(morphology_near_edges(inner, cv::MORPH_ERODE, disc5) != expected), 0);
  EXPECT_THROW(morphology_near_edges(cv::Mat(4, 4, CV_8UC3), cv::MORPH_ERODE, rect), InputError);
  EXPECT_THROW(morphology_near_edges(view, cv::MORPH_OPEN, rect), InputError);
  EXPECT_THROW(morphology_near_edges(view, cv::MORPH_ERODE, cv::Mat::ones(4, 4, CV_8UC1)), InputError);
}

}  // namespace
}  // namespace qdslam
