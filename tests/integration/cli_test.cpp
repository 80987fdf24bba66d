// The programs as a researcher uses them: generate a sequence, evaluate trajectories and clouds
// against its ground truth, and get clear errors for bad input.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/io/calibration.hpp"
#include "core/io/ply.hpp"
#include "core/io/tum.hpp"
#include "integration/run_program.hpp"

namespace qdslam {
namespace {

using testing::read_json;
using testing::run_program;
using testing::TempDir;
namespace fs = std::filesystem;

// One small sequence shared by the tests of this file (generation is the slow part).
class Cli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    const auto r = run_program(QDSLAM_SYNTH_EXE, "--output " + dir_->str("seq") +
                                                     " --width 160 --height 120 --frames 12 --seed 3 --depth");
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static std::string seq(const std::string& f = "") { return dir_->str("seq") + (f.empty() ? "" : "/" + f); }
  static TempDir* dir_;
};
TempDir* Cli::dir_ = nullptr;

TEST_F(Cli, SynthWritesTheContractFiles) {
  for (const char* f : {"groundtruth.tum", "calibration.yaml", "camera_info.yaml", "surface.ply", "README.txt"}) {
    EXPECT_TRUE(fs::exists(seq(f))) << f;
  }
  EXPECT_EQ(read_tum(seq("groundtruth.tum")).size(), 12u);
  EXPECT_TRUE(fs::exists(seq("frames/000000.png")));
  EXPECT_TRUE(fs::exists(seq("frames/000011.png")));
  EXPECT_TRUE(fs::exists(seq("depth/000011.png")));
  EXPECT_FALSE(read_ply_mesh(seq("surface.ply")).faces.empty());
}

TEST_F(Cli, EvalTrajRecoversAKnownSimilarity) {
  // The estimate is the ground truth seen through a known Sim3 (s = 0.25): ATE must vanish after alignment.
  Trajectory est = read_tum(seq("groundtruth.tum"));
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Sim3 S{0.25, R, Eigen::Vector3d(5, -3, 2)};
  for (auto& p : est) p.T_w_c = S.apply(p.T_w_c);
  write_tum(dir_->str("est.tum"), est);
  const auto r = run_program(QDSLAM_EVAL_EXE, "traj --gt " + seq("groundtruth.tum") + " --est " + dir_->str("est.tum") +
                                                  " --json " + dir_->str("traj.json") + " --plot " +
                                                  dir_->str("traj.png"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto j = read_json(dir_->str("traj.json"));
  EXPECT_LT(j["ate"]["rmse"].get<double>(), 1e-6);
  EXPECT_NEAR(j["alignment"]["scale"].get<double>(), 4.0, 1e-6);  // maps the estimate back: 1 / 0.25
  EXPECT_EQ(j["matched"].get<int>(), 12);
  EXPECT_GT(fs::file_size(dir_->str("traj.png")), 1000u);
}

TEST_F(Cli, GroundTruthDepthFusesOntoTheSurfaceMesh) {
  auto r = run_program(QDSLAM_DEPTH2CLOUD_EXE, "--sequence " + seq() + " --stride 4 --output " + dir_->str("gt.ply"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_program(QDSLAM_EVAL_EXE, "cloud --cloud " + dir_->str("gt.ply") + " --mesh " + seq("surface.ply") +
                                       " --align none --min-views 1 --json " + dir_->str("cloud.json") + " --plot " +
                                       dir_->str("cloud.png"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto j = read_json(dir_->str("cloud.json"));
  // Depth is quantised to 0.01 mm and the mesh is what was rendered: the cloud lies on it.
  EXPECT_LT(j["distance"]["rmse"].get<double>(), 0.05) << j.dump(2);
  EXPECT_GT(j["fraction_within_threshold"].get<double>(), 0.99);
  EXPECT_GT(fs::file_size(dir_->str("cloud.png")), 1000u);
}

// qdslam-eval points: a reference grid and a cloud that is the same grid moved by a known Sim3
// and offset 0.01 along z; given the inverse Sim3 every overlapping reference point lies 0.01 from
// the cloud; a point far from the cloud does not overlap.
TEST_F(Cli, PointsEvaluationMeasuresTheOffsetAfterTheSim3) {
  PointCloud reference, cloud;
  const Sim3 S{2.0, Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix(), Eigen::Vector3d(1, 2, 3)};
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) {
      const Eigen::Vector3d p(0.1 * i, 0.1 * j, 5.0);
      reference.points.push_back(p.cast<float>());
      cloud.points.push_back((S * (p + Eigen::Vector3d(0, 0, 0.01))).cast<float>());
    }
  reference.points.push_back(Eigen::Vector3f(100.0f, 100.0f, 5.0f));
  write_ply(dir_->str("reference.ply"), reference);
  write_ply(dir_->str("cloud.ply"), cloud);
  std::ofstream(dir_->str("T.txt")) << S.inverse().matrix() << "\n";
  const auto r = run_program(QDSLAM_EVAL_EXE, "points --cloud " + dir_->str("cloud.ply") + " --points " +
                                                  dir_->str("reference.ply") + " --transform " + dir_->str("T.txt") +
                                                  " --overlap-distance 0.05 --json " + dir_->str("points.json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto j = read_json(dir_->str("points.json"));
  EXPECT_EQ(j["overlapping"].get<int>(), 400);
  EXPECT_EQ(j["reference_points"].get<int>(), 401);
  EXPECT_NEAR(j["median"].get<double>(), 0.01, 1e-4);
  EXPECT_NEAR(j["rmse"].get<double>(), 0.01, 1e-4);
  const auto bad = run_program(QDSLAM_EVAL_EXE, "points --cloud " + dir_->str("cloud.ply") + " --points " +
                                                    dir_->str("reference.ply"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("--overlap-distance"), std::string::npos) << bad.output;
}

TEST_F(Cli, MissingFilesAreNamed) {
  auto r = run_program(QDSLAM_EVAL_EXE, "traj --gt /nonexistent/gt.tum --est " + seq("groundtruth.tum"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/nonexistent/gt.tum"), std::string::npos) << r.output;
  r = run_program(QDSLAM_EVAL_EXE, "cloud --cloud /nonexistent/c.ply --mesh " + seq("surface.ply"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/nonexistent/c.ply"), std::string::npos) << r.output;
  r = run_program(QDSLAM_RUN_EXE, "--dataset /nonexistent/seq --output " + dir_->str("run_missing"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/nonexistent/seq"), std::string::npos) << r.output;
}

TEST_F(Cli, BadArgumentsAreRejectedWithAReason) {
  auto r = run_program(QDSLAM_SYNTH_EXE, "--output " + dir_->str("tiny") + " --width 10 --height 10");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("width"), std::string::npos) << r.output;
  r = run_program(QDSLAM_EVAL_EXE, "traj --gt a --est b --align affine");
  EXPECT_NE(r.exit_code, 0);
}

TEST_F(Cli, ConfigCheckNamesTheBadKey) {
  const std::string bad = dir_->str("bad.yaml");
  std::ofstream(bad) << "densify:\n  tau: 3.5\n";
  auto r = run_program(QDSLAM_CONFIG_EXE, bad + " --check");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("densify.tau"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("3.5"), std::string::npos) << r.output;
  r = run_program(QDSLAM_CONFIG_EXE, "");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.output.find("alpha_min: 0.05"), std::string::npos);
}

// The clinical preset hands the run a calibration without its lens distortion (k1 about -0.12):
// the sparse passes recover k1 from the recording and the run goes on with it.
TEST_F(Cli, RefineCalibrationRecoversTheUnmodelledDistortion) {
  const std::string data = dir_->str("clinical"), out = dir_->str("refined");
  auto r =
      run_program(QDSLAM_SYNTH_EXE, "--output " + data + " --clinical --width 320 --height 240 --frames 150 --seed 1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_program(QDSLAM_RUN_EXE, "--dataset " + data + " --calibration " + data + "/calibration_given.yaml --output " +
                                      out + " --no-dense --refine-calibration");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("calibration pass 1/"), std::string::npos) << r.output;
  const CameraIntrinsics truth = read_calibration(data + "/calibration.yaml");
  const CameraIntrinsics given = read_calibration(data + "/calibration_given.yaml");
  const CameraIntrinsics refined = read_calibration(out + "/calibration_refined.yaml");
  const CameraIntrinsics ros = read_calibration(out + "/camera_info_refined.yaml");
  EXPECT_EQ(refined.fx, ros.fx);
  EXPECT_EQ(refined.dist, ros.dist);
  ASSERT_EQ(given.dist[0], 0.0);
  ASSERT_LT(truth.dist[0], -0.05);
  EXPECT_NEAR(refined.dist[0], truth.dist[0], 0.02);
  const auto s = read_json(out + "/summary.json");
  ASSERT_TRUE(s.contains("self_calibration")) << s.dump(2);
  const auto& passes = s["self_calibration"]["passes"];
  ASSERT_GE(passes.size(), 2u);  // the first moves k1 far, so a second pass checks it
  EXPECT_FALSE(passes[0]["parameters"].empty());
  EXPECT_EQ(s["calibration"]["dist"][0].get<double>(), refined.dist[0]);
  EXPECT_EQ(s["self_calibration"]["given"]["dist"][0].get<double>(), 0.0);

  r = run_program(QDSLAM_RUN_EXE, "--dataset " + data + " --output " + dir_->str("refined2") + " --load-map " + out +
                                      "/map.qdmap --refine-calibration");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("--refine-calibration"), std::string::npos) << r.output;
}

TEST_F(Cli, EveryProgramHasHelp) {
  for (const char* exe : {QDSLAM_SYNTH_EXE, QDSLAM_EVAL_EXE, QDSLAM_DEPTH2CLOUD_EXE, QDSLAM_CONFIG_EXE, QDSLAM_RUN_EXE}) {
    const auto r = run_program(exe, "--help");
    EXPECT_EQ(r.exit_code, 0) << exe;
    EXPECT_NE(r.output.find("--"), std::string::npos) << exe;
  }
}

}  // namespace
}  // namespace qdslam
