// Correspondence and matrix files for the initial cloud alignment.
#include "core/eval/eval_input.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "core/base/error.hpp"
#include "core/eval/alignment.hpp"
#include "test_shapes.hpp"

namespace qdslam {
namespace {

std::string write_temp(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() / ("qdslam_eval_input_" + name);
  std::ofstream(path) << text;
  return path.string();
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "";
}

TEST(EvalInput, CorrespondencesGiveHornInitialisation) {
  const Sim3 truth = test::make_sim3(12.0, {0, 1, 1}, 0.5, {3, 2, 1});
  const std::vector<Eigen::Vector3d> src = {{0, 0, 0}, {1, 0, 0.2}, {0.1, 1, 0}, {0.5, 0.5, 0.5}};
  std::ostringstream text;
  text.precision(17);
  text << "# cloud xyz  mesh XYZ\n\n";
  for (const auto& p : src) {
    const Eigen::Vector3d q = truth * p;
    text << p.x() << " " << p.y() << " " << p.z() << "   " << q.x() << " " << q.y() << " " << q.z() << "  # landmark\n";
  }
  const Correspondences c = read_correspondences(write_temp("good.txt", text.str()));
  ASSERT_EQ(c.src.size(), 4u);
  const Sim3 T = horn_alignment(c.src, c.dst);
  EXPECT_NEAR(T.s, 12.0, 1e-9);
  EXPECT_LT((T.t - truth.t).norm(), 1e-9);
}

TEST(EvalInput, BadCorrespondenceFilesNameFileAndLine) {
  const std::string five = write_temp("five.txt", "0 0 0 1 1 1\n1 2 3 4 5\n");
  EXPECT_NE(message_of([&] { read_correspondences(five); }).find(five + ":2"), std::string::npos);
  const std::string word = write_temp("word.txt", "0 0 0 1 1 x\n");
  EXPECT_NE(message_of([&] { read_correspondences(word); }).find(word + ":1"), std::string::npos);
  const std::string two = write_temp("two.txt", "0 0 0 1 1 1\n1 0 0 2 1 1\n");
  EXPECT_NE(message_of([&] { read_correspondences(two); }).find("at least 3"), std::string::npos);
  EXPECT_NE(message_of([] { read_correspondences("/nonexistent/corr.txt"); }).find("/nonexistent/corr.txt"),
            std::string::npos);
}

TEST(EvalInput, MatrixFileRoundTrip) {
  const Sim3 truth = test::make_sim3(2.5, {1, 0, 0}, 0.3, {1, -2, 3});
  std::ostringstream text;
  text.precision(17);
  text << "# cloud -> mesh\n" << truth.matrix() << "\n";
  const Sim3 T = read_sim3_matrix(write_temp("m.txt", text.str()));
  EXPECT_NEAR(T.s, 2.5, 1e-12);
  EXPECT_LT((T.R - truth.R).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((T.t - truth.t).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(EvalInput, BadMatricesAreIoErrors) {
  const std::string short_m = write_temp("short.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n");
  EXPECT_NE(message_of([&] { read_sim3_matrix(short_m); }).find("12 numbers"), std::string::npos);
  const std::string shear = write_temp("shear.txt", "1 0.5 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  EXPECT_NE(message_of([&] { read_sim3_matrix(shear); }).find(shear), std::string::npos);
  const std::string row = write_temp("row.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n");
  EXPECT_NE(message_of([&] { read_sim3_matrix(row); }).find("bottom row"), std::string::npos);
  const std::string mirror = write_temp("mirror.txt", "-1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  EXPECT_THROW(read_sim3_matrix(mirror), IoError);
}

}  // namespace
}  // namespace qdslam
