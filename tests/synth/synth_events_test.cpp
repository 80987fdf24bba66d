// The procedure events of qdslam-synth: events.txt lists what was asked at the frames it
// acts on; blackout frames are dark and the others are not; the occluder covers about 40 % of
// its frames and the masks mark exactly what it changes; dense smoke flattens the image; the
// swing is several times faster than the sweep and blurred; the loop ends on the start pose;
// the long sweep revisits the cavity; output is deterministic per seed, neutral without
// events, and bad lists are rejected naming the value and the allowed ones.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "core/base/error.hpp"
#include "core/io/tum.hpp"
#include "synth/synth_test_files.hpp"
#include "tools/synth/camera_model.hpp"
#include "tools/synth/events.hpp"
#include "tools/synth/renderer.hpp"
#include "tools/synth/sequence.hpp"
#include "tools/synth/texture.hpp"
#include "tools/synth/writer.hpp"

namespace qdslam::synth {
namespace {
namespace fs = std::filesystem;

constexpr int kFrames = 90;

SynthConfig events_config(const fs::path& dir, const std::string& events, std::uint64_t seed = 7) {
  SynthConfig c = test::small_config(dir, 160, 120, kFrames);
  c.seed = seed;
  c.events = parse_event_list(events);
  return c;
}

fs::path temp_dir(const std::string& name) { return test::temp_dir("events_" + name); }

struct Listed {
  int first = 0, last = 0;
  double parameter = 0.0;
};

std::map<std::string, Listed> read_events(const fs::path& file) {
  std::map<std::string, Listed> out;
  std::istringstream in(test::slurp(file));
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream l(line);
    std::string kind;
    Listed e;
    l >> kind >> e.first >> e.last >> e.parameter;
    EXPECT_FALSE(l.fail()) << line;
    EXPECT_FALSE(out.count(kind)) << "listed twice: " << kind;
    out[kind] = e;
  }
  return out;
}

cv::Mat grey(const fs::path& dir, int i) {
  return cv::imread((dir / "frames" / frame_file_name(i)).string(), cv::IMREAD_GRAYSCALE);
}
cv::Mat colour(const fs::path& dir, int i) { return cv::imread((dir / "frames" / frame_file_name(i)).string()); }
cv::Mat mask(const fs::path& dir, int i) {
  return cv::imread((dir / "masks" / frame_file_name(i)).string(), cv::IMREAD_UNCHANGED);
}

double angle_deg(const SE3d& a, const SE3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180.0 / M_PI;
}

// Mean gradient magnitude of the lightly smoothed grey image: lower when blurred.
double sharpness(const cv::Mat& bgr) {
  cv::Mat g, s, gx, gy, mag;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  cv::GaussianBlur(g, s, cv::Size(5, 5), 1.0);
  cv::Sobel(s, gx, CV_32F, 1, 0);
  cv::Sobel(s, gy, CV_32F, 0, 1);
  cv::magnitude(gx, gy, mag);
  return cv::mean(mag)[0];
}

// One sequence with every event, and one with only the events that move the camera, so that the
// two have the same poses (and exposure) and differ by the occlusion and the smoke alone.
class SynthEvents : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    all_ = new fs::path(temp_dir("all"));
    moves_ = new fs::path(temp_dir("moves"));
    generate_sequence(events_config(*all_, "all"), nullptr);
    generate_sequence(events_config(*moves_, "blackout,swing,loop"), nullptr);
    events_ = new std::map<std::string, Listed>(read_events(*all_ / "events.txt"));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*all_);
    fs::remove_all(*moves_);
    delete all_;
    delete moves_;
    delete events_;
  }
  static const Listed& event(const std::string& kind) { return events_->at(kind); }
  static bool in(const std::string& kind, int i) { return i >= event(kind).first && i <= event(kind).last; }
  static fs::path* all_;
  static fs::path* moves_;
  static std::map<std::string, Listed>* events_;
};
fs::path* SynthEvents::all_ = nullptr;
fs::path* SynthEvents::moves_ = nullptr;
std::map<std::string, Listed>* SynthEvents::events_ = nullptr;

TEST_F(SynthEvents, EventsFileListsWhatWasAsked) {
  std::set<std::string> kinds;
  for (const auto& [k, e] : *events_) kinds.insert(k);
  EXPECT_EQ(kinds, (std::set<std::string>{"blackout", "occlusion", "smoke", "swing", "loop"}));
  std::vector<std::pair<int, int>> spans;
  for (const auto& [k, e] : *events_) {
    EXPECT_GE(e.first, 1) << k;  // the first frame is never touched: the loop returns to it
    EXPECT_LE(e.first, e.last) << k;
    EXPECT_LT(e.last, kFrames) << k;
    spans.emplace_back(e.first, e.last);
  }
  std::sort(spans.begin(), spans.end());
  for (std::size_t i = 1; i < spans.size(); ++i) EXPECT_GT(spans[i].first, spans[i - 1].second) << "events overlap";
  EXPECT_EQ(event("loop").last, kFrames - 1);
  EXPECT_NEAR(event("occlusion").parameter, 0.4, 0.01);
  EXPECT_GE(event("swing").parameter, 10.0);
  EXPECT_LE(event("swing").parameter, 14.0);
  // Each event is on the same frames whichever others are asked for.
  const auto subset = read_events(*moves_ / "events.txt");
  EXPECT_EQ(subset.size(), 3u);
  for (const char* k : {"blackout", "swing", "loop"}) {
    ASSERT_TRUE(subset.count(k)) << k;
    EXPECT_EQ(subset.at(k).first, event(k).first) << k;
    EXPECT_EQ(subset.at(k).last, event(k).last) << k;
  }
  const std::string readme = test::slurp(*all_ / "README.txt");
  EXPECT_NE(readme.find("Procedure events"), std::string::npos);
  for (const char* k : {"blackout", "occlusion", "smoke", "swing", "loop"}) {
    EXPECT_NE(readme.find(std::string("* ") + k + ": frames " + std::to_string(event(k).first) + "-" +
                          std::to_string(event(k).last)),
              std::string::npos)
        << k;
  }
}

TEST_F(SynthEvents, BlackoutFramesAreDarkAndTheOthersAreNot) {
  int dark = 0;
  for (int i = 0; i < kFrames; ++i) {
    const cv::Mat g = grey(*all_, i);
    ASSERT_FALSE(g.empty()) << i;
    cv::Scalar mean, sd;
    cv::meanStdDev(g, mean, sd);
    if (in("blackout", i)) {
      ++dark;
      EXPECT_LT(mean[0], 10.0) << i;
      EXPECT_GT(sd[0], 0.2) << i;  // a little sensor noise, not a constant image
    } else {
      EXPECT_GT(mean[0], 40.0) << i;
    }
  }
  EXPECT_GE(dark, 3);
  // The camera keeps moving through the blackout and every frame has its pose.
  const Trajectory gt = read_tum((*all_ / "groundtruth.tum").string());
  ASSERT_EQ(gt.size(), static_cast<std::size_t>(kFrames));
  for (int i = event("blackout").first; i <= event("blackout").last; ++i) {
    EXPECT_GT(
        (gt[static_cast<std::size_t>(i)].T_w_c.translation() - gt[static_cast<std::size_t>(i - 1)].T_w_c.translation())
            .norm(),
        0.05)
        << i;
  }
}

// Same poses and exposure without the occluder: the frames differ exactly on masked pixels.
TEST_F(SynthEvents, OcclusionCoversAboutFortyPercentAndTheMasksMarkIt) {
  int occluded = 0;
  for (int i = 0; i < kFrames; ++i) {
    const cv::Mat m = mask(*all_, i);
    ASSERT_FALSE(m.empty()) << "the occlusion writes masks/: " << i;
    const double fraction = cv::countNonZero(m) / static_cast<double>(m.total());
    if (!in("occlusion", i)) {
      EXPECT_EQ(fraction, 0.0) << i;
      continue;
    }
    ++occluded;
    EXPECT_GE(fraction, 0.30) << i;
    EXPECT_LE(fraction, 0.50) << i;
    const cv::Mat a = colour(*all_, i), b = colour(*moves_, i);
    int changed_marked = 0, changed_unmarked = 0;
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x) {
        const bool changed = a.at<cv::Vec3b>(y, x) != b.at<cv::Vec3b>(y, x);
        (m.at<std::uint8_t>(y, x) ? changed_marked : changed_unmarked) += changed ? 1 : 0;
      }
    EXPECT_EQ(changed_unmarked, 0) << i;
    EXPECT_GT(changed_marked, cv::countNonZero(m) * 9 / 10) << i;
  }
  EXPECT_GE(occluded, 5);
}

TEST_F(SynthEvents, DenseSmokeFlattensTheImage) {
  int smoky = 0;
  for (int i = event("smoke").first; i <= event("smoke").last; ++i) {
    cv::Scalar m0, s0, m1, s1;
    cv::meanStdDev(grey(*moves_, i), m0, s0);
    cv::meanStdDev(grey(*all_, i), m1, s1);
    EXPECT_GT(m1[0], m0[0]) << i;  // a bright veil
    const int u4 = 4 * (i - event("smoke").first + 1) / (event("smoke").last - event("smoke").first + 2);
    if (u4 == 1) {  // the dense middle of the episode
      ++smoky;
      EXPECT_LT(s1[0], 0.5 * s0[0]) << i;
    }
  }
  EXPECT_GE(smoky, 3);
  // Outside the episode (and the occlusion) nothing changes.
  for (int i = 0; i < kFrames; ++i) {
    if (in("smoke", i) || in("occlusion", i)) continue;
    EXPECT_EQ(test::slurp(*all_ / "frames" / frame_file_name(i)), test::slurp(*moves_ / "frames" / frame_file_name(i)))
        << i;
  }
}

TEST_F(SynthEvents, SwingIsSeveralTimesTheUsualSpeedAndBlurred) {
  const Trajectory gt = read_tum((*all_ / "groundtruth.tum").string());
  ASSERT_EQ(gt.size(), static_cast<std::size_t>(kFrames));
  auto pose = [&](int i) { return gt[static_cast<std::size_t>(i)].T_w_c; };
  std::vector<double> steps;
  double swing_max = 0.0;
  for (int i = 1; i < kFrames; ++i) {
    const double a = angle_deg(pose(i - 1), pose(i));
    steps.push_back(a);
    if (in("swing", i) || in("swing", i - 1)) swing_max = std::max(swing_max, a);
  }
  std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
  const double median = steps[steps.size() / 2];
  EXPECT_GT(swing_max, 4.0 * median) << "median " << median << " deg/frame";

  // ... and back: without the swing the poses are the same outside it, far off at its height.
  const fs::path still = temp_dir("still");
  generate_sequence(events_config(still, "blackout,loop"), nullptr);
  const Trajectory plain = read_tum((still / "groundtruth.tum").string());
  ASSERT_EQ(plain.size(), gt.size());
  double off_max = 0.0;
  for (int i = 0; i < kFrames; ++i) {
    const double off = angle_deg(pose(i), plain[static_cast<std::size_t>(i)].T_w_c);
    if (in("swing", i)) {
      off_max = std::max(off_max, off);
    } else {
      EXPECT_LT(off, 1e-6) << i;
    }
  }
  EXPECT_GT(off_max, 0.8 * event("swing").parameter);
  EXPECT_LE(off_max, event("swing").parameter + 1e-6);

  // Blurred: the swing's fastest frame against the same pose rendered sharp, with the schedule's
  // own poses and the sequence's exposure (a frame outside the swing comes out identical).
  const SynthConfig c = events_config(*all_, "all");
  SceneOptions so;
  so.seed = c.seed;
  so.spacing_mm = c.mesh_spacing;
  const Scene scene(so);
  const TissueTexture texture(scene, c.seed, c.texel);
  const SweepTrajectory sweep(scene, c.seed, (c.frames - 1) / c.fps);
  const CameraIntrinsics k = make_intrinsics(c.width, c.height, c.hfov_deg);
  const EventSchedule schedule(c, sweep, k);
  const Trajectory poses = schedule.sample(c.frames, c.fps);
  RenderOptions ro;
  ro.supersample = c.supersample;
  ro.noise_sigma = c.noise;
  ro.seed = c.seed;
  ro.exposure = Renderer::auto_exposure(scene, poses);
  Renderer renderer(scene, texture, k, ro);
  auto sharp = [&](int i) {
    return renderer.render(poses[static_cast<std::size_t>(i)].T_w_c, static_cast<std::uint64_t>(i));
  };
  const int before = event("swing").first - 1;
  EXPECT_EQ(cv::norm(sharp(before), colour(*all_, before), cv::NORM_INF), 0.0);
  int fastest = event("swing").first;
  double fastest_rate = 0.0;
  for (int i = event("swing").first; i <= event("swing").last; ++i) {
    const double rate = angle_deg(pose(i - 1), pose(i + 1));
    if (rate > fastest_rate) {
      fastest_rate = rate;
      fastest = i;
    }
  }
  const double blurred = sharpness(colour(*all_, fastest)), unblurred = sharpness(sharp(fastest));
  EXPECT_LT(blurred, 0.8 * unblurred) << "frame " << fastest << ": " << blurred << " blurred, " << unblurred
                                      << " sharp";
  fs::remove_all(still);
}

TEST_F(SynthEvents, LoopReturnsToTheStartPose) {
  const Trajectory gt = read_tum((*all_ / "groundtruth.tum").string());
  ASSERT_EQ(gt.size(), static_cast<std::size_t>(kFrames));
  const SE3d& first = gt.front().T_w_c;
  const SE3d& last = gt.back().T_w_c;
  EXPECT_LT((first.translation() - last.translation()).norm(), 1e-3);
  EXPECT_LT(angle_deg(first, last), 1e-3);
  // It got there by moving back smoothly from where the sweep had taken it.
  const int start = event("loop").first - 1;
  EXPECT_GT((gt[static_cast<std::size_t>(start)].T_w_c.translation() - first.translation()).norm(), 30.0);
  EXPECT_NEAR(event("loop").parameter,
              (gt[static_cast<std::size_t>(start)].T_w_c.translation() - first.translation()).norm(), 1e-3);
  const int n = kFrames - 1 - start;
  const double mid = (gt[static_cast<std::size_t>(start + n / 2)].T_w_c.translation() - first.translation()).norm();
  EXPECT_LT(mid, 0.75 * event("loop").parameter);
  for (int i = start + 1; i < kFrames; ++i) {
    const double step =
        (gt[static_cast<std::size_t>(i)].T_w_c.translation() - gt[static_cast<std::size_t>(i - 1)].T_w_c.translation())
            .norm();
    EXPECT_LT(step, 3.0 * event("loop").parameter / n) << i;  // no jump
  }
  // The last image is the first one again, up to the sensor noise.
  const double same = cv::norm(colour(*all_, 0), colour(*all_, kFrames - 1), cv::NORM_L1) / (160.0 * 120.0 * 3.0);
  const double apart = cv::norm(colour(*all_, 0), colour(*all_, start), cv::NORM_L1) / (160.0 * 120.0 * 3.0);
  EXPECT_LT(same, 3.0);
  EXPECT_GT(apart, 4.0 * same);
}

TEST_F(SynthEvents, SameSeedIsByteIdenticalOtherSeedPlacesThemElsewhere) {
  const fs::path again = temp_dir("again");
  generate_sequence(events_config(again, "all"), nullptr);
  std::set<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(*all_))
    if (e.is_regular_file()) files.insert(fs::relative(e.path(), *all_).string());
  EXPECT_GT(files.size(), static_cast<std::size_t>(2 * kFrames));
  for (const auto& f : files) EXPECT_TRUE(test::slurp(*all_ / f) == test::slurp(again / f)) << f;
  fs::remove_all(again);
  SynthConfig other = events_config("/tmp/unused", "all", 8);
  SceneOptions so;
  so.seed = other.seed;
  so.spacing_mm = 2.0;
  const Scene scene(so);
  const SweepTrajectory sweep(scene, other.seed, (kFrames - 1) / other.fps);
  const EventSchedule s(other, sweep, make_intrinsics(160, 120, other.hfov_deg));
  bool moved = false;
  for (const auto& e : s.events())
    if (e.kind != "loop") moved = moved || e.first != event(e.kind).first;
  EXPECT_TRUE(moved);
}

// Without events nothing changes: the schedule is neutral and no events file appears.
TEST(SynthEventsDefault, NoEventsIsNeutral) {
  SceneOptions so;
  so.spacing_mm = 2.0;
  const Scene scene(so);
  const SweepTrajectory sweep(scene, 1, 10.0);
  SynthConfig c;
  const EventSchedule s(c, sweep, make_intrinsics(160, 120, 70.0));
  EXPECT_TRUE(s.empty());
  for (double t = 0.0; t <= 10.0; t += 0.37) {
    EXPECT_EQ(s.pose_at(t).matrix(), sweep.pose_at(t).matrix()) << t;
    EXPECT_EQ(s.smoke(t), 0.0);
    EXPECT_EQ(s.smoke_fill(t), 0.0);
  }
  for (int i = 0; i < 300; ++i) {
    EXPECT_FALSE(s.blackout(i));
    EXPECT_FALSE(s.blurred(i));
    EXPECT_FALSE(s.occluder(i, i / 30.0, SE3d::Identity()).has_value());
  }
  EXPECT_EQ(s.readme_section(), "");
  EXPECT_FALSE(c.writes_masks());

  const fs::path d = temp_dir("default");
  SynthConfig run = test::small_config(d, 96, 72, 31);
  generate_sequence(run, nullptr);
  EXPECT_FALSE(fs::exists(d / "events.txt"));
  EXPECT_FALSE(fs::exists(d / "masks"));
  EXPECT_EQ(test::slurp(d / "README.txt").find("Procedure events"), std::string::npos);
  EXPECT_EQ(test::slurp(d / "README.txt").find("Long sweep"), std::string::npos);
  // The poses are the plain sweep's, to the printed precision.
  const Scene full([&] {
    SceneOptions o;
    o.seed = run.seed;
    o.spacing_mm = run.mesh_spacing;
    return o;
  }());
  const Trajectory expect = SweepTrajectory(full, run.seed, 30 / run.fps).sample(31, run.fps);
  const Trajectory gt = read_tum((d / "groundtruth.tum").string());
  ASSERT_EQ(gt.size(), expect.size());
  for (std::size_t i = 0; i < gt.size(); ++i) {
    EXPECT_LT((gt[i].T_w_c.translation() - expect[i].T_w_c.translation()).norm(), 1e-9) << i;
  }
  fs::remove_all(d);
}

// The long sweep crosses the cavity again and again and comes back over the tissue it saw.
TEST(SynthLongSweep, FigureOfEightRevisitsTheCavity) {
  SceneOptions so;
  so.spacing_mm = 2.0;
  const Scene scene(so);
  const double pass = 10.0, duration = 60.0, fps = 20.0;
  const SweepTrajectory sweep(scene, 1, duration, pass);
  EXPECT_TRUE(sweep.long_sweep());
  int crossings = 0;
  bool left = true;
  double fastest = 0.0;
  int slow = 0, samples = 0;
  SE3d prev = sweep.pose_at(0.0);
  for (double t = 0.0; t <= duration; t += 1.0 / fps) {
    const double x = sweep.target_at(t).x();
    if (left && x > 35.0) {
      ++crossings;
      left = false;
    } else if (!left && x < -35.0) {
      ++crossings;
      left = true;
    }
    const SE3d T = sweep.pose_at(t);
    const auto axis = scene.raycast(T.translation(), T.linear().col(2));
    ASSERT_TRUE(axis.has_value()) << t;
    EXPECT_GE(*axis, 55.0) << t;
    EXPECT_LE(*axis, 155.0) << t;
    const double speed = (T.translation() - prev.translation()).norm() * fps;
    fastest = std::max(fastest, speed);
    // It never stops, even where it turns; the look-at angles can all but cancel the target's
    // motion for a moment now and then.
    if (t > 0.0) {
      EXPECT_GT(speed, 0.5) << t;
      slow += speed < 3.0 ? 1 : 0;
      ++samples;
    }
    prev = T;
  }
  EXPECT_LE(slow, samples / 100);
  EXPECT_GE(crossings, 5);
  EXPECT_LT(fastest, 100.0);  // mm/s: still a hand-held sweep
  // Revisits: every target of the first pass is passed again within 8 mm in a later pass.
  for (double t = 0.5; t < pass; t += 1.0) {
    const Eigen::Vector3d p = sweep.target_at(t);
    double nearest = 1e9;
    for (double u = 2.0 * pass; u <= duration; u += 0.05)
      nearest = std::min(nearest, (sweep.target_at(u) - p).head<2>().norm());
    EXPECT_LT(nearest, 8.0) << t;
  }
  // Without a pass length it is the one crossing it always was.
  const SweepTrajectory once(scene, 1, duration);
  EXPECT_FALSE(once.long_sweep());
  EXPECT_LT(once.target_at(0.0).x(), -35.0);
  EXPECT_GT(once.target_at(duration).x(), 35.0);
}

// --retrace: the camera goes over the sweep's first seconds forward and back on the same path.
TEST(SynthSweep, RetracedSweepGoesBackAndForthOverTheSamePath) {
  SceneOptions so;
  so.seed = 1;
  const Scene scene(so);
  const double retrace = 5.0;
  const SweepTrajectory plain(scene, 1, 20.0), retraced(scene, 1, 20.0, 0.0, retrace);
  const auto same = [](const SE3d& a, const SE3d& b) { return (a.matrix() - b.matrix()).norm() < 1e-9; };
  for (const double t : {0.0, 1.3, 2.0, 4.9, 5.0}) {
    EXPECT_TRUE(same(retraced.pose_at(t), plain.pose_at(t))) << t;                // the first pass as it was
    EXPECT_TRUE(same(retraced.pose_at(2 * retrace - t), plain.pose_at(t))) << t;  // back over the same poses
    EXPECT_TRUE(same(retraced.pose_at(t + 2 * retrace), plain.pose_at(t))) << t;  // and again
    EXPECT_TRUE(same(retraced.pose_at(t + 2 * retrace), retraced.pose_at(t + 4 * retrace))) << t;
  }
  EXPECT_FALSE(same(plain.pose_at(8.0), plain.pose_at(2.0)));  // the plain sweep moves on
  // Continuous at the turns: neighbouring frames stay close.
  const double dt = 1.0 / 30.0;
  const double step = (plain.pose_at(retrace).translation() - plain.pose_at(retrace - dt).translation()).norm();
  EXPECT_LE((retraced.pose_at(retrace + dt).translation() - retraced.pose_at(retrace).translation()).norm(),
            1.0001 * step + 1e-9);
  EXPECT_EQ(retraced.path_time(7.0), 3.0);
  EXPECT_EQ(retraced.path_time(-0.5), 0.5);
  EXPECT_EQ(plain.path_time(7.0), 7.0);
}

void expect_error(const std::function<void()>& f, const std::vector<std::string>& words) {
  try {
    f();
    ADD_FAILURE() << "accepted";
  } catch (const ConfigError& e) {
    for (const auto& w : words) EXPECT_NE(std::string(e.what()).find(w), std::string::npos) << e.what();
  }
}

TEST(SynthEventsConfig, RejectsBadListsNamingTheValueAndTheAllowedOnes) {
  const std::string allowed = "blackout, occlusion, smoke, swing, loop, all";
  EXPECT_EQ(parse_event_list("loop, smoke,loop"), (std::vector<std::string>{"smoke", "loop"}));
  EXPECT_EQ(parse_event_list("all").size(), 5u);
  expect_error([] { parse_event_list("blackout,flood"); }, {"--events", "'flood'", allowed});
  expect_error([] { parse_event_list("Smoke"); }, {"'Smoke'", allowed});
  expect_error([] { parse_event_list(""); }, {"--events", "empty", allowed});
  expect_error([] { parse_event_list("smoke,"); }, {"--events", "empty"});
  expect_error([] { parse_event_list("smoke,,swing"); }, {"--events", "empty"});
  SynthConfig c = test::small_config("/tmp/unused", 160, 120, 60);
  c.events = {"flood"};
  expect_error([&] { c.validate(); }, {"--events", "'flood'", "blackout, occlusion"});
  c.events = {"smoke", "smoke"};
  expect_error([&] { c.validate(); }, {"--events", "'smoke'", "twice"});
  c.events = {"smoke"};
  c.frames = 29;
  expect_error([&] { c.validate(); }, {"--frames 29", "--events", "30"});
  c.frames = 30;
  EXPECT_NO_THROW(c.validate());
  c.pass_seconds = 1.0;
  expect_error([&] { c.validate(); }, {"--pass-seconds", "[2, 600]"});
  c.pass_seconds = 10.0;
  c.retrace_seconds = 0.5;
  expect_error([&] { c.validate(); }, {"--retrace", "[1, 600]"});
  c.retrace_seconds = 1.0;  // the 30 frames last 0.97 s
  expect_error([&] { c.validate(); }, {"--retrace", "shorter than the sequence"});
  c.frames = 60;
  EXPECT_NO_THROW(c.validate());
}

// The program's own messages, where it has been built.
TEST(SynthEventsConfig, CommandLineNamesTheBadEvent) {
  const fs::path exe = fs::path(QDSLAM_BINARY_DIR) / "tools/synth/qdslam-synth";
  if (!fs::exists(exe)) GTEST_SKIP() << exe << " not built";
  const fs::path d = temp_dir("cli");
  const std::string cmd = exe.string() + " -o " + d.string() + " --frames 40 --events smoke,flood 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[256];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int status = ::pclose(p);
  EXPECT_NE(status, 0);
  EXPECT_NE(out.find("'flood' is not one of blackout, occlusion, smoke, swing, loop, all"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(d / "frames"));
  fs::remove_all(d);
}

}  // namespace
}  // namespace qdslam::synth
