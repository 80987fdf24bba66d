// TUM trajectory and KITTI pose files: exact round trips, normalisation, and errors that name
// the file and the line.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

#include "core/base/error.hpp"
#include "core/io/tum.hpp"
#include "temp_dir.hpp"

namespace qdslam {
namespace {

using ::testing::HasSubstr;

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "no error";
}

TEST(Tum, RoundTripIsExactTo1e9) {
  test::TempDir dir;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Trajectory traj;
  for (int i = 0; i < 50; ++i) {
    StampedPose p;
    p.timestamp = std::round((1305031102.175304 + 0.033333 * i) * 1e6) / 1e6;  // TUM keeps microseconds
    p.T_w_c.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    p.T_w_c.translation() = Eigen::Vector3d(std::round(u(rng) * 1e8) / 1e8, -12.5 + i * 0.25, 1234.5678);
    traj.push_back(p);
  }
  write_tum(dir.file("t.tum"), traj);
  const Trajectory r = read_tum(dir.file("t.tum"));
  ASSERT_EQ(r.size(), traj.size());
  for (std::size_t i = 0; i < r.size(); ++i) {
    EXPECT_NEAR(r[i].timestamp, traj[i].timestamp, 1e-9) << i;
    EXPECT_LT((r[i].T_w_c.translation() - traj[i].T_w_c.translation()).norm(), 1e-9) << i;
    EXPECT_LT((r[i].T_w_c.linear() - traj[i].T_w_c.linear()).cwiseAbs().maxCoeff(), 1e-9) << i;
  }
}

TEST(Tum, NormalisesQuaternionsAndSkipsComments) {
  test::TempDir dir;
  const std::string path = dir.write("q.txt",
                                     "# timestamp tx ty tz qx qy qz qw\n\n"
                                     "1.0 1 2 3 0 0 0 2\n"
                                     "  2.5\t0 0 0 0 0 0.6 0.8   \r\n");
  const Trajectory t = read_tum(path);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_TRUE(t[0].T_w_c.linear().isApprox(Eigen::Matrix3d::Identity(), 1e-15));
  EXPECT_EQ(t[0].T_w_c.translation(), Eigen::Vector3d(1, 2, 3));
  EXPECT_DOUBLE_EQ(t[1].timestamp, 2.5);
  const Eigen::Matrix3d R = t[1].T_w_c.linear();
  EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd(R).angle(), 2 * std::atan2(0.6, 0.8), 1e-12);
}

TEST(Tum, MalformedLinesNameFileAndLine) {
  test::TempDir dir;
  const std::string good = "# header\n0 0 0 0 0 0 0 1\n";
  EXPECT_THAT(error_of([&] { read_tum(dir.write("few.tum", good + "1 0 0 0 0 0 1\n")); }),
              HasSubstr("few.tum: line 3: expected 8 fields"));
  EXPECT_THAT(error_of([&] { read_tum(dir.write("word.tum", good + good + "1 0 0 zero 0 0 0 1\n")); }),
              HasSubstr("word.tum: line 5"));
  EXPECT_THAT(error_of([&] { read_tum(dir.write("zero.tum", good + "1 0 0 0 0 0 0 0\n")); }),
              HasSubstr("zero.tum: line 3: the quaternion has zero norm"));
  EXPECT_THAT(error_of([&] { read_tum(dir.write("inf.tum", "1 0 inf 0 0 0 0 1\n")); }), HasSubstr("line 1"));
  EXPECT_THAT(error_of([&] { read_tum(dir.file("missing.tum")); }), HasSubstr("missing.tum"));
}

TEST(Kitti, PosesAreReorthonormalisedAndTimed) {
  test::TempDir dir;
  // Row 2 has a rotation about y printed with 6 digits, as in the official files.
  const double a = 0.3;
  char row[256];
  std::snprintf(row, sizeof(row), "%.6e 0 %.6e 1.5 0 1 0 -2 %.6e 0 %.6e 30.25\n", std::cos(a), std::sin(a),
                -std::sin(a), std::cos(a));
  const std::string path = dir.write("poses.txt", std::string("1 0 0 0 0 1 0 0 0 0 1 0\n") + row);
  const Trajectory t = read_kitti_poses(path);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_DOUBLE_EQ(t[1].timestamp, 0.1);
  EXPECT_EQ(t[1].T_w_c.translation(), Eigen::Vector3d(1.5, -2, 30.25));
  const Eigen::Matrix3d R = t[1].T_w_c.linear();
  EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-14);
  EXPECT_NEAR(R.determinant(), 1.0, 1e-14);
  EXPECT_NEAR(Eigen::AngleAxisd(R).angle(), a, 1e-6);

  const Trajectory timed = read_kitti_poses(path, {10.0, 10.05});
  EXPECT_DOUBLE_EQ(timed[1].timestamp, 10.05);
  EXPECT_THAT(error_of([&] { read_kitti_poses(path, {1.0}); }), HasSubstr("2 poses but 1 timestamps"));
}

TEST(Kitti, MalformedLinesNameFileAndLine) {
  test::TempDir dir;
  EXPECT_THAT(error_of([&] { read_kitti_poses(dir.write("p.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")); }),
              HasSubstr("p.txt: line 2: expected 12 numbers"));
  EXPECT_THAT(error_of([&] { read_kitti_poses(dir.write("s.txt", "2 0 0 0 0 1 0 0 0 0 1 0\n")); }),
              HasSubstr("s.txt: line 1: the 3x3 part is not a rotation"));
}

}  // namespace
}  // namespace qdslam
