// The quality report without ground truth as a surgeon's research engineer uses it: qdslam-run
// writes the held-out-view check of its cloud into summary.json, qdslam-eval consistency finds the
// same from the run's files (and counts the points on instruments when given their masks), and a
// cloud, map or mask folder it cannot use is named.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/io/ply.hpp"
#include "integration/run_program.hpp"

namespace qdslam {
namespace {

using testing::read_json;
using testing::run_program;
using testing::TempDir;
namespace fs = std::filesystem;

// A short clinical sweep (instruments with their masks, the perturbed calibration), mapped and
// densified once for the tests of this file.
class Quality : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    auto r = run_program(QDSLAM_SYNTH_EXE,
                         "--output " + seq() + " --clinical --width 320 --height 240 --frames 90 --seed 3");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    r = run_program(QDSLAM_RUN_EXE, "--dataset " + seq() + " --calibration " + seq("/calibration_given.yaml") +
                                        " --output " + run() + " --quiet");
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::string seq(const std::string& f = "") { return dir_->str("seq") + f; }
  static std::string run(const std::string& f = "") { return dir_->str("run") + f; }
  static TempDir* dir_;
};
TempDir* Quality::dir_ = nullptr;

TEST_F(Quality, TheRunReportsTheHeldOutCheckOfItsCloud) {
  const auto s = read_json(run("/summary.json"));
  ASSERT_TRUE(s.contains("dense")) << s.dump(2);
  const auto& q = s["dense"]["quality"];
  ASSERT_TRUE(q.contains("agreeing_fraction")) << q.dump(2);
  EXPECT_GT(q["compared_pixels"].get<double>(), 1000.0);
  EXPECT_GT(q["agreeing_fraction"].get<double>(), 0.2);
  EXPECT_LE(q["agreeing_fraction"].get<double>(), 1.0);
  EXPECT_GT(q["median_relative"].get<double>(), 0.0);
  EXPECT_LT(q["median_relative"].get<double>(), 0.05);
  EXPECT_GT(q["coverage"].get<double>(), 0.05);
  EXPECT_LE(q["coverage"].get<double>(), 1.0);
  EXPECT_EQ(q["keyframes"].size(), q["keyframes_checked"].get<std::size_t>());
  const PointCloud cloud = read_ply_cloud(run("/dense.ply"));
  ASSERT_NE(cloud.scalar("keyframe"), nullptr) << "the PLY names the keyframe of each point";
}

TEST_F(Quality, ConsistencyFromTheFilesAgreesWithTheRunAndCountsInstrumentPoints) {
  const auto r =
      run_program(QDSLAM_EVAL_EXE, "consistency --map " + run("/map.qdmap") + " --cloud " + run("/dense.ply") +
                                       " --masks " + seq("/masks") + " --json " + dir_->str("consistency.json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("agreeing within 1.0 % of depth"), std::string::npos) << r.output;
  const auto j = read_json(dir_->str("consistency.json"));
  const auto q = read_json(run("/summary.json"))["dense"]["quality"];
  // The run checks against its incremental depth maps, the tool against batch ones of the same map.
  EXPECT_NEAR(j["agreeing_fraction"].get<double>(), q["agreeing_fraction"].get<double>(), 0.1);
  EXPECT_NEAR(j["coverage"].get<double>(), q["coverage"].get<double>(), 0.1);
  const PointCloud cloud = read_ply_cloud(run("/dense.ply"));
  EXPECT_GT(j["instrument_points_checked"].get<double>(), 0.9 * static_cast<double>(cloud.size()));
  // The instrument mask keeps the instruments out of the cloud; a few points on a mask's edge remain.
  EXPECT_LT(j["instrument_fraction"].get<double>(), 0.01);
  // Split into measured points and those the hole filling interpolated across an instrument.
  EXPECT_EQ(j["instrument_points_measured"].get<std::size_t>() + j["instrument_points_interpolated"].get<std::size_t>(),
            j["instrument_points"].get<std::size_t>());
  EXPECT_NE(r.output.find(" measured, "), std::string::npos) << r.output;
}

// The instrument masks scored against the sequence's true masks: most instrument pixels covered,
// the grown mask at least as many, little tissue taken; a mask folder that runs short is named.
TEST_F(Quality, InstrumentMasksAreScoredAgainstTheTrueOnes) {
  const auto r =
      run_program(QDSLAM_EVAL_EXE, "masks --dataset " + seq() + " --every 3 --json " + dir_->str("masks.json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("of the instrument pixels"), std::string::npos) << r.output;
  const auto j = read_json(dir_->str("masks.json"));
  EXPECT_EQ(j["frames"].get<std::size_t>(), 30u);
  EXPECT_EQ(j["per_frame"].size(), 30u);
  ASSERT_GT(j["frames_with_instrument"].get<std::size_t>(), 0u);
  EXPECT_GT(j["true_fraction"].get<double>(), 0.0);
  const double strict = j["strict"]["recall"].get<double>(), grown = j["grown"]["recall"].get<double>();
  // At 320x240 the 4-pixel grid is coarse for the thin tips (at 1280x720: 91 % and 97 %).
  EXPECT_GT(strict, 0.4);
  EXPECT_GT(grown, strict + 0.05) << "the growth covers the tinted tips";
  EXPECT_GE(j["grown"]["masked_pixels"].get<std::size_t>(), j["strict"]["masked_pixels"].get<std::size_t>());
  EXPECT_LT(j["grown"]["beyond_margin_fraction"].get<double>(), 0.01);
  // Fewer masks than frames.
  const fs::path one = dir_->str("one_mask");
  fs::create_directories(one);
  fs::copy_file(fs::path(seq("/masks")) / "000000.png", one / "000000.png", fs::copy_options::overwrite_existing);
  const auto bad = run_program(QDSLAM_EVAL_EXE, "masks --dataset " + seq() + " --masks " + one.string());
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("has 1 masks"), std::string::npos) << bad.output;
}

TEST_F(Quality, WhatTheCheckCannotUseIsNamed) {
  // A cloud without the keyframe property (the sparse cloud).
  auto r = run_program(QDSLAM_EVAL_EXE, "consistency --map " + run("/map.qdmap") + " --cloud " + run("/sparse.ply"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("'keyframe' property"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("computing their depth maps"), std::string::npos) << "refused before any work";
  // A mask folder without masks, and one with too few.
  const std::string empty = dir_->str("no_masks"), few = dir_->str("few_masks");
  fs::create_directories(empty);
  fs::create_directories(few);
  fs::copy_file(seq("/masks/000000.png"), few + "/000000.png");
  r = run_program(QDSLAM_EVAL_EXE,
                  "consistency --map " + run("/map.qdmap") + " --cloud " + run("/dense.ply") + " --masks " + empty);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("no mask images"), std::string::npos) << r.output;
  r = run_program(QDSLAM_EVAL_EXE,
                  "consistency --map " + run("/map.qdmap") + " --cloud " + run("/dense.ply") + " --masks " + few);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("1 masks"), std::string::npos) << r.output;
  // A map saved without keyframe images (a run with --no-dense).
  r = run_program(QDSLAM_RUN_EXE, "--dataset " + seq() + " --output " + dir_->str("sparse_run") +
                                      " --no-dense --quiet --max-frames 40");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_program(QDSLAM_EVAL_EXE,
                  "consistency --map " + dir_->str("sparse_run/map.qdmap") + " --cloud " + run("/dense.ply"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("carry no images"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace qdslam
