// The SLAM stages end to end: a small synthetic sweep (exact ground truth), the real KITTI and
// sinus sequences, determinism of the sequential mode, the threaded mode, and bad input.
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>
#include <thread>

#include "core/eval/trajectory_eval.hpp"
#include "core/io/frame_source.hpp"
#include "core/io/tum.hpp"
#include "core/map/map_file.hpp"
#include "core/pipeline/backfill.hpp"
#include "core/pipeline/slam_system.hpp"
#include "integration/run_program.hpp"
#include "integration/small_sweep.hpp"
#include "tools/synth/sequence.hpp"

namespace qdslam {
namespace {

namespace fs = std::filesystem;

struct RunResult {
  std::size_t frames = 0;
  Trajectory estimate, groundtruth;
  std::optional<std::size_t> first_tracked;
  MapSnapshotPtr map;
  std::vector<std::string> reasons;
  std::size_t keyframes_requested = 0;
};

// paced: frames arrive at the recorded rate (as from a camera) instead of as fast as possible.
// replay: SlamSystem::set_replay (a free-running threaded replay waits for each mapping request).
RunResult run_slam(const std::string& dataset, RunMode mode, SystemConfig config = {}, std::size_t max_frames = 0,
                   bool paced = false, bool replay = false) {
  auto source = open_dataset(dataset);
  const PinholeCamera camera(*source->calibration());
  SlamSystem slam(config, camera, mode);
  slam.set_replay(replay);
  RunResult r;
  const cv::Mat mask = source->fov_mask();
  const auto start = std::chrono::steady_clock::now();
  while (auto f = source->next()) {
    if (max_frames && r.frames >= max_frames) break;
    if (paced && source->fps() > 0) {
      std::this_thread::sleep_until(start + std::chrono::duration<double>(static_cast<double>(r.frames) / source->fps()));
    }
    const TrackingOutput out = slam.track(f->image, f->index, f->timestamp, mask);
    if (out.state_changed) r.reasons.push_back(std::to_string(out.frame_index) + ": " + out.reason);
    if (out.T_w_c) {
      r.estimate.push_back({out.timestamp, *out.T_w_c});
      if (!r.first_tracked) r.first_tracked = out.frame_index;
    }
    if (f->T_w_c_gt) r.groundtruth.push_back({f->timestamp, *f->T_w_c_gt});
    ++r.frames;
  }
  slam.flush();
  r.map = slam.map();
  r.keyframes_requested = slam.keyframes_requested();
  return r;
}

// Every keyframe has its densification masks: tracking defers them, the mapping stage makes them.
void expect_densification_masks(const MapSnapshot& map) {
  for (const auto& [id, kf] : map.keyframes) {
    ASSERT_TRUE(kf.frame);
    EXPECT_FALSE(kf.frame->valid_mask.empty()) << "keyframe " << id;
    EXPECT_TRUE(kf.frame->view_mask.empty()) << "keyframe " << id;
  }
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}

// A short synthetic sweep generated once for the suite.
class SynthSlam : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    synth::generate_sequence(testing::small_sweep(dir_->str("seq"), 90, "slam_test"), nullptr);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static SystemConfig small_config() {
    SystemConfig c;
    c.features.num_features = 1000;
    return c;
  }
  static testing::TempDir* dir_;
};
testing::TempDir* SynthSlam::dir_ = nullptr;

TEST_F(SynthSlam, TracksTheSweepAccurately) {
  const RunResult r = run_slam(dir_->str("seq"), RunMode::kSequential, small_config());
  ASSERT_TRUE(r.first_tracked.has_value()) << join(r.reasons);
  EXPECT_LE(*r.first_tracked, 15u) << join(r.reasons);
  // Every frame after initialisation is tracked.
  EXPECT_EQ(r.estimate.size(), r.frames - *r.first_tracked) << join(r.reasons);
  const auto ate = evaluate_trajectory(r.estimate, r.groundtruth);
  // Regression guard at this small size (320x240: few features); the 640x480 figures are in docs/status.md.
  EXPECT_LT(ate.ate_rmse_percent, 3.0) << "ATE " << ate.ate.rmse << " mm";
  ASSERT_TRUE(r.map);
  EXPECT_GE(r.map->keyframes.size(), 4u);
  EXPECT_GE(r.map->landmarks.size(), 300u);
  expect_densification_masks(*r.map);
}

TEST_F(SynthSlam, SequentialModeIsDeterministic) {
  const RunResult a = run_slam(dir_->str("seq"), RunMode::kSequential, small_config(), 40);
  const RunResult b = run_slam(dir_->str("seq"), RunMode::kSequential, small_config(), 40);
  ASSERT_EQ(a.estimate.size(), b.estimate.size());
  ASSERT_FALSE(a.estimate.empty());
  for (size_t i = 0; i < a.estimate.size(); ++i) {
    EXPECT_EQ(a.estimate[i].T_w_c.matrix(), b.estimate[i].T_w_c.matrix()) << "frame " << i;
  }
}

// The baseline criterion alone keeps the map growing: with the landmark-ratio and frame-count
// triggers out of reach, keyframes come only from keyframe_max_baseline_ratio and their number
// follows it (a smaller ratio, more keyframes); with it off, tracking runs off the two initial
// keyframes' map.
TEST_F(SynthSlam, KeyframesFollowTheBaselineOverDepth) {
  auto run_with = [&](double ratio) {
    SystemConfig c = small_config();
    c.tracking.keyframe_tracked_ratio = 0.1;  // "weak" only after losing 90 % of the landmarks
    c.tracking.keyframe_comfort_tracked = 0;  // the ratio and the baseline at every frame
    c.tracking.keyframe_max_gap = 1000;       // never "overdue" by frame count
    c.tracking.keyframe_max_baseline_ratio = ratio;
    return run_slam(dir_->str("seq"), RunMode::kSequential, c, 60);
  };
  const RunResult off = run_with(0.0), coarse = run_with(0.08), fine = run_with(0.02);
  ASSERT_TRUE(off.map && coarse.map && fine.map);
  EXPECT_LE(off.map->keyframes.size(), 2u) << join(off.reasons);
  EXPECT_GT(coarse.map->keyframes.size(), 2u) << join(coarse.reasons);
  EXPECT_GT(fine.map->keyframes.size(), coarse.map->keyframes.size());
  ASSERT_TRUE(fine.first_tracked.has_value());
  EXPECT_EQ(fine.estimate.size(), fine.frames - *fine.first_tracked) << join(fine.reasons);
}

// Keyframes by need: while tracking is comfortable a keyframe comes when the frame lost
// keyframe_lost_ratio of what frames tracked since the last one, not two frames after every keyframe
// as the reference's ratio has it. On a 640x480 sweep (frames track 250-700 landmarks) that asks for
// fewer keyframes, tracks every frame and keeps the accuracy; a stricter lost ratio asks for more.
TEST(KeyframesByNeed, ComfortableTrackingAsksForKeyframesByLostLandmarks) {
  testing::TempDir dir;
  synth::SynthConfig sweep = testing::small_sweep(dir.str("seq"), 90, "slam_test");
  sweep.width = 640;
  sweep.height = 480;
  synth::generate_sequence(sweep, nullptr);
  auto run_with = [&](int comfort, double lost) {
    SystemConfig c;
    c.tracking.keyframe_comfort_tracked = comfort;
    c.tracking.keyframe_lost_ratio = lost;
    return run_slam(dir.str("seq"), RunMode::kSequential, c);
  };
  const RunResult ratio_rule = run_with(0, 0.7), by_need = run_with(250, 0.7), strict = run_with(250, 0.9);
  ASSERT_TRUE(ratio_rule.map && by_need.map && strict.map);
  const auto a = evaluate_trajectory(ratio_rule.estimate, ratio_rule.groundtruth);
  const auto b = evaluate_trajectory(by_need.estimate, by_need.groundtruth);
  std::printf("keyframe requests: ratio rule %zu (ATE %.3f %%), by need %zu (%.3f %%), lost ratio 0.9: %zu\n",
              ratio_rule.keyframes_requested, a.ate_rmse_percent, by_need.keyframes_requested, b.ate_rmse_percent,
              strict.keyframes_requested);
  EXPECT_LT(by_need.keyframes_requested, 0.8 * static_cast<double>(ratio_rule.keyframes_requested));
  EXPECT_GT(strict.keyframes_requested, by_need.keyframes_requested);
  ASSERT_TRUE(by_need.first_tracked.has_value());
  EXPECT_EQ(by_need.estimate.size(), by_need.frames - *by_need.first_tracked) << join(by_need.reasons);
  EXPECT_LT(b.ate_rmse_percent, std::max(0.5, 1.5 * a.ate_rmse_percent));
}

// Threaded mode with frames arriving at 30 fps: mapping runs on its own thread and tracking must not
// wait for it. Known limit (issue 3 notes): at this size local mapping cannot keep up with the keyframe
// rate tracking asks for, and tracking is lost after ~40 frames; the guard below is what holds today.
TEST_F(SynthSlam, ThreadedModeTracksToo) {
  const RunResult r = run_slam(dir_->str("seq"), RunMode::kThreaded, small_config(), 0, true);
  ASSERT_TRUE(r.first_tracked.has_value()) << join(r.reasons);
  EXPECT_GE(r.estimate.size(), 30u) << join(r.reasons);
#if !defined(__SANITIZE_THREAD__)
  // Accuracy in threaded mode depends on how far mapping keeps up; under TSan's slowdown it does not.
  const auto ate = evaluate_trajectory(r.estimate, r.groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 5.0);
#endif
  ASSERT_TRUE(r.map);
  EXPECT_GE(r.map->keyframes.size(), 3u);
  expect_densification_masks(*r.map);
}

// mapping.thread_nice lowers the priority of local mapping's thread (named after its stage).
TEST(ThreadedMode, LocalMappingRunsAtItsNiceIncrement) {
  SystemConfig config;
  config.mapping.thread_nice = 3;
  const PinholeCamera camera(CameraIntrinsics{320, 240, 300, 300, 160, 120});
  const int want = std::min(19, getpriority(PRIO_PROCESS, 0) + 3);
  SlamSystem slam(config, camera, RunMode::kThreaded);
  int seen = -100;
  // The thread sets its own priority as it starts.
  for (int attempt = 0; attempt < 200 && seen != want; ++attempt) {
    for (const auto& task : fs::directory_iterator("/proc/self/task")) {
      std::ifstream comm(task.path() / "comm");
      std::string name;
      std::getline(comm, name);
      if (name == "qd:local_mappin")
        seen = getpriority(PRIO_PROCESS, static_cast<id_t>(std::stoi(task.path().filename().string())));
    }
    if (seen != want) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(seen, want);
}

TEST_F(SynthSlam, BadFramesNeverCrashAndSayWhy) {
  auto source = open_dataset(dir_->str("seq"));
  const PinholeCamera camera(*source->calibration());
  SlamSystem slam(small_config(), camera, RunMode::kSequential);
  std::size_t i = 0;
  double t = 0;
  for (; i < 30; ++i) {
    auto f = source->next();
    t = f->timestamp;
    slam.track(f->image, f->index, f->timestamp);
  }
  const cv::Size sz(camera.width(), camera.height());
  cv::Mat noise(sz, CV_8UC3);
  cv::randu(noise, 0, 255);
  const std::vector<std::pair<std::string, cv::Mat>> bad = {
      {"empty", cv::Mat()},
      {"wrong size", cv::Mat(100, 100, CV_8UC3, cv::Scalar(80, 80, 160))},
      {"black", cv::Mat(sz, CV_8UC3, cv::Scalar(0, 0, 0))},
      {"saturated", cv::Mat(sz, CV_8UC3, cv::Scalar(255, 255, 255))},
      {"noise", noise},
      {"16-bit", cv::Mat(sz, CV_16UC3, cv::Scalar(1000, 1000, 1000))},
  };
  for (const auto& [name, img] : bad) {
    t += 1.0 / 30;
    const TrackingOutput out = slam.track(img, ++i, t);
    EXPECT_FALSE(out.T_w_c && name != "noise") << name;
    if (out.skipped || out.state == TrackingState::kLost) {
      EXPECT_FALSE(out.reason.empty()) << name;
    }
  }
  // Time going backwards or standing still: the frame is skipped with the reason.
  auto f = source->next();
  t += 1.0 / 30;
  TrackingOutput out = slam.track(f->image, ++i, t);
  EXPECT_FALSE(out.skipped) << out.reason;
  out = slam.track(f->image, ++i, t);
  EXPECT_TRUE(out.skipped);
  EXPECT_NE(out.reason.find("timestamp"), std::string::npos) << out.reason;
  out = slam.track(f->image, ++i, t - 1.0);
  EXPECT_TRUE(out.skipped);
  out = slam.track(f->image, ++i, std::nan(""));
  EXPECT_TRUE(out.skipped);
  // And a calibration that does not match the frames is a clear error at the first frame.
  out = slam.track(cv::Mat(camera.height() + 1, camera.width(), CV_8UC3, cv::Scalar(60, 60, 150)), ++i, t + 1.0);
  EXPECT_TRUE(out.skipped);
  EXPECT_NE(out.reason.find("calibration"), std::string::npos) << out.reason;
}

TEST_F(SynthSlam, SavedMapReloadsAndRelocalises) {
  const std::string out_dir = dir_->str("run1");
  auto r = testing::run_program(QDSLAM_RUN_EXE, "--dataset " + dir_->str("seq") + " --output " + out_dir +
                                                    " --max-frames 60 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"trajectory.tum", "keyframes.tum", "sparse.ply", "map.qdmap", "summary.json"}) {
    EXPECT_TRUE(fs::exists(out_dir + "/" + f)) << f;
  }
  const LoadedMap loaded = load_map(out_dir + "/map.qdmap");
  EXPECT_GE(loaded.map->keyframe_count(), 3u);
  // Localisation only against the saved map: frames are tracked without new keyframes.
  r = testing::run_program(QDSLAM_RUN_EXE, "--dataset " + dir_->str("seq") + " --output " + dir_->str("run2") +
                                               " --load-map " + out_dir + "/map.qdmap --localization-only --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_GT(read_tum(dir_->str("run2") + "/trajectory.tum").size(), 40u) << r.output;
}

TEST(Backfill, GapsRunOutwardsFromTheLivePoses) {
  const std::vector<bool> posed = {false, false, false, true, true, false, true, false, false};
  const auto gaps = backfill_gaps(posed);
  ASSERT_EQ(gaps.size(), 3u);
  EXPECT_EQ(gaps[0].frames, (std::vector<std::size_t>{2, 1, 0}));  // before initialisation: backwards
  EXPECT_EQ(gaps[1].frames, (std::vector<std::size_t>{5}));
  EXPECT_EQ(gaps[2].frames, (std::vector<std::size_t>{7, 8}));      // after a loss: forwards
  EXPECT_TRUE(backfill_gaps({true, true}).empty());
  EXPECT_EQ(backfill_gaps({false, false}).front().frames, (std::vector<std::size_t>{0, 1}));
}

TEST_F(SynthSlam, RelocalisesARolledCameraByItsWords) {
  // The frame of a keyframe, the camera rolled by 180 degrees (the principal point is the image
  // centre, so the rotated image is what the rolled camera sees): thumbnails no longer look alike,
  // the bag of words does not change.
  const RunResult r = run_slam(dir_->str("seq"), RunMode::kSequential, small_config());
  ASSERT_TRUE(r.map);
  ASSERT_GE(r.map->keyframe_order.size(), 6u);
  auto source = open_dataset(dir_->str("seq"));
  const auto K = *source->calibration();
  ASSERT_NEAR(K.cx, (K.width - 1) / 2.0, 1.0);
  const PinholeCamera camera(K);
  const auto& kf = *r.map->keyframe(r.map->keyframe_order[r.map->keyframe_order.size() / 2]);
  std::optional<Frame> frame;
  while ((frame = source->next()) && frame->index != kf.frame->frame_index) {
  }
  ASSERT_TRUE(frame);
  cv::Mat rolled;
  cv::rotate(frame->image, rolled, cv::ROTATE_180);
  SystemConfig config = small_config();
  config.tracking.localization_only = true;
  Tracker tracker(tracker_config(config), camera);
  tracker.use_loaded_map(r.map);
  const TrackingOutput out = tracker.process(rolled, 0, 0.0, r.map);
  ASSERT_TRUE(out.T_w_c) << out.reason;
  // The camera centre is where the keyframe's is; the optical axis the same.
  EXPECT_LT((out.T_w_c->translation() - kf.T_w_c.translation()).norm(), 0.05 * 1.0) << out.reason;
  EXPECT_GT(out.T_w_c->linear().col(2).dot(kf.T_w_c.linear().col(2)), 0.99);
  EXPECT_LT(out.T_w_c->linear().col(0).dot(kf.T_w_c.linear().col(0)), -0.99) << "rolled by 180 degrees";
}

// qdslam-run --no-dense on the suite's sweep: its live and its back-filled (full) trajectory.
struct BackfilledRun {
  testing::ProgramResult program;
  Trajectory live, full;
};
BackfilledRun run_backfilled(const std::string& dataset, const std::string& out_dir, const std::string& args = "") {
  BackfilledRun r;
  r.program = testing::run_program(QDSLAM_RUN_EXE,
                                   "--dataset " + dataset + " --output " + out_dir + " --no-dense --quiet " + args);
  if (r.program.exit_code == 0) {
    r.live = read_tum(out_dir + "/trajectory.tum");
    r.full = read_tum(out_dir + "/trajectory_full.tum");
  }
  return r;
}

TEST_F(SynthSlam, ARunFromAStartFrameIsBackfilledFromIt) {
  // --start-frame skips frames unread, in the run and in the back-fill: the poses are of the frames
  // from it, each at its own time and place.
  const auto [r, live, full] =
      run_backfilled(dir_->str("seq"), dir_->str("start_frame"), "--start-frame 20 --max-frames 50");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Trajectory gt = read_tum(dir_->str("seq") + "/groundtruth.tum");
  ASSERT_LT(live.size(), 50u) << "the first frames should have no live pose";
  ASSERT_EQ(full.size(), 50u) << r.output;
  for (std::size_t i = 0; i < full.size(); ++i) EXPECT_DOUBLE_EQ(full[i].timestamp, gt[20 + i].timestamp) << i;
  const Trajectory gt_run(gt.begin() + 20, gt.begin() + 70);
  EXPECT_LT(evaluate_trajectory(full, gt_run).ate_rmse_percent,
            1.5 * evaluate_trajectory(live, gt_run).ate_rmse_percent + 0.1);
}

TEST_F(SynthSlam, FramesWithoutALivePoseAreBackfilled) {
  // Frames tracking cannot pose live (here those before initialisation) are localised afterwards
  // against the final map, and where they are is right.
  const std::string out_dir = dir_->str("backfill");
  const auto [r, live, full] = run_backfilled(dir_->str("seq"), out_dir);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Trajectory gt = read_tum(out_dir + "/groundtruth.tum");
  ASSERT_LT(live.size(), gt.size()) << "the first frames should have no live pose";
  EXPECT_EQ(full.size(), gt.size()) << r.output;
  std::ifstream sources(out_dir + "/trajectory_full_sources.txt");
  std::string line;
  std::size_t backfilled = 0, lines = 0;
  while (std::getline(sources, line)) {
    if (line.empty() || line[0] == '#') continue;
    ++lines;
    if (line.find(" backfilled") != std::string::npos) ++backfilled;
  }
  EXPECT_EQ(lines, full.size());
  EXPECT_EQ(backfilled, full.size() - live.size());
  const auto ate_live = evaluate_trajectory(live, gt), ate_full = evaluate_trajectory(full, gt);
  EXPECT_LT(ate_full.ate_rmse_percent, 1.5 * ate_live.ate_rmse_percent + 0.1);
  // mapping.csv: one line per keyframe request, local mapping's CPU by step and the snapshot's size.
  std::ifstream csv(out_dir + "/mapping.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header,
            "request,map_keyframes,map_landmarks,mapping_cpu_ms,insert_cpu_ms,triangulate_cpu_ms,fuse_cpu_ms,"
            "ba_cpu_ms,cull_cpu_ms,snapshot_cpu_ms,masks_cpu_ms,snapshot_changes,loop_cpu_ms,mapping_wall_ms");
  std::size_t requests = 0, with_changes = 0;
  for (std::string row; std::getline(csv, row);) {
    ++requests;
    std::vector<std::string> cells;
    std::stringstream ss(row);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
    ASSERT_EQ(cells.size(), 14u) << row;
    if (std::stoul(cells[11]) > 0) ++with_changes;
  }
  const auto summary = nlohmann::json::parse(std::ifstream(out_dir + "/summary.json"));
  EXPECT_EQ(requests, summary.at("keyframes_requested").get<std::size_t>());
  EXPECT_EQ(with_changes, requests) << "every keyframe changes the map its snapshot shows";
  // A frame that shows nothing of the map gets no pose.
  auto source = open_dataset(dir_->str("seq"));
  const PinholeCamera camera(*source->calibration());
  const LoadedMap loaded = load_map(out_dir + "/map.qdmap");
  // Without densification keyframes keep no images (the saved map neither), which the back-fill
  // does not need: it localises with features and thumbnails ...
  for (const auto& [id, kf] : loaded.map->keyframes()) {
    ASSERT_TRUE(kf.frame);
    EXPECT_TRUE(kf.frame->gray.empty() && kf.frame->color.empty() && kf.frame->valid_mask.empty()) << "keyframe " << id;
    EXPECT_FALSE(kf.frame->thumbnail.empty()) << "keyframe " << id;
    // ... but the colour at each keypoint (the sparse cloud's colours), saved in the map file.
    EXPECT_EQ(kf.frame->keypoint_colors.size(), kf.frame->keypoints.size()) << "keyframe " << id;
  }
  Backfiller filler(SystemConfig{}, camera, loaded.map->snapshot());
  filler.start_gap();
  EXPECT_FALSE(filler.localize(cv::Mat(camera.height(), camera.width(), CV_8UC3, cv::Scalar(40, 40, 40)), 0));
  const auto first = source->next();
  ASSERT_TRUE(first);
  EXPECT_TRUE(filler.localize(first->image, first->index)) << "frame 0 is in the map";
}

RunResult run_real(const std::string& name, std::size_t max_frames = 0, SystemConfig config = {}) {
  const std::string path = std::string(QDSLAM_DATA_DIR) + "/" + name;
  if (!fs::exists(path)) ADD_FAILURE() << "real data missing: " << path << " (../shared/data beside the repository)";
  return run_slam(path, RunMode::kSequential, std::move(config), max_frames);
}

TEST(RealSlam, Kitti06) {
  const RunResult r = run_real("kitti06_frames0-50");
  ASSERT_EQ(r.frames, 51u);
  ASSERT_TRUE(r.first_tracked.has_value()) << join(r.reasons);
  const double tracked = static_cast<double>(r.estimate.size()) / static_cast<double>(r.frames);
  EXPECT_GE(tracked, 0.8) << join(r.reasons);
  const auto ate = evaluate_trajectory(r.estimate, r.groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 1.0) << "ATE " << ate.ate.rmse << " m over " << ate.gt_path_length << " m";
}

// Forward motion outruns local mapping when frames come as fast as they can be read: as a live
// camera (tracking never waits) only ~20 of the 51 frames stay tracked. A replay waits for each
// mapping request and gives the sequential run's trajectory, pose for pose.
TEST(RealSlam, Kitti06FreeRunningReplayTracksAsSequential) {
  const std::string path = std::string(QDSLAM_DATA_DIR) + "/kitti06_frames0-50";
  ASSERT_TRUE(fs::exists(path)) << "real data missing: " << path << " (../shared/data beside the repository)";
  const RunResult replay = run_slam(path, RunMode::kThreaded, SystemConfig{}, 0, false, true);
  const RunResult sequential = run_slam(path, RunMode::kSequential, SystemConfig{});
  ASSERT_EQ(replay.frames, 51u);
  EXPECT_GE(replay.estimate.size(), 50u) << join(replay.reasons);
  ASSERT_EQ(replay.estimate.size(), sequential.estimate.size());
  for (std::size_t i = 0; i < replay.estimate.size(); ++i) {
    EXPECT_EQ(replay.estimate[i].timestamp, sequential.estimate[i].timestamp);
    EXPECT_TRUE(replay.estimate[i].T_w_c.isApprox(sequential.estimate[i].T_w_c, 1e-12)) << "frame " << i;
  }
  const auto ate = evaluate_trajectory(replay.estimate, replay.groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 0.2);
}

TEST(RealSlam, SinusEndoscopy) {
  const RunResult r = run_real("sinus_endoscopy_liu_seg13");
  ASSERT_EQ(r.frames, 35u);
  ASSERT_TRUE(r.first_tracked.has_value()) << join(r.reasons);
  EXPECT_LE(*r.first_tracked, 10u) << join(r.reasons);
  const double tracked = static_cast<double>(r.estimate.size()) / static_cast<double>(r.frames);
  EXPECT_GE(tracked, 0.6) << join(r.reasons);
}

// Low texture: the sinus frames 100-140 approach smooth, dark mucosa beside an overexposed septum.
// Detected at full 1920x1080 resolution without equalisation, tracking is lost at frame ~116 and
// never recovers; the default HD detection (downscaled to 960 px, equalised) holds through it.
TEST(RealSlam, LowTextureSinusStaysTracked) {
  const std::size_t frames = 140;
  const RunResult r = run_real("sinus_endoscopy_liu_seq2603", frames);
  ASSERT_EQ(r.frames, frames);
  ASSERT_TRUE(r.first_tracked.has_value()) << join(r.reasons);
  EXPECT_GE(static_cast<double>(r.estimate.size()), 0.95 * static_cast<double>(frames)) << join(r.reasons);
  const auto ate = evaluate_trajectory(r.estimate, r.groundtruth);
  EXPECT_LT(ate.ate_rmse_percent, 3.0) << "ATE " << ate.ate.rmse << " over " << ate.gt_path_length;
}

}  // namespace
}  // namespace qdslam
