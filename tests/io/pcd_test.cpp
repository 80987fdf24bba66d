// PCD v0.7 writer/reader: round trips, the exact header PCL expects, PCL's packed rgb, files in
// the shapes PCL itself writes (padding, multi-count fields, organised clouds with NaN) and errors.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <cstring>
#include <random>

#include "core/base/error.hpp"
#include "core/io/io_util.hpp"
#include "core/io/pcd.hpp"
#include "temp_dir.hpp"

namespace qdslam {
namespace {

using ::testing::HasSubstr;

PointCloud make_cloud(std::size_t n) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-5.f, 5.f);
  std::uniform_int_distribution<int> byte(0, 255);
  PointCloud c;
  ScalarField conf{"confidence", {}}, views{"views", {}};
  for (std::size_t i = 0; i < n; ++i) {
    c.points.emplace_back(u(rng), u(rng), u(rng) + 10.f);
    c.normals.push_back(Eigen::Vector3f(u(rng), u(rng), u(rng)).normalized());
    c.colors.push_back({static_cast<std::uint8_t>(byte(rng)), static_cast<std::uint8_t>(byte(rng)),
                        static_cast<std::uint8_t>(byte(rng))});
    conf.values.push_back(u(rng) * 1e-4f);
    views.values.push_back(static_cast<float>(i % 9));
  }
  c.scalars = {conf, views};
  return c;
}

class PcdRoundTrip : public ::testing::TestWithParam<PcdFormat> {};

TEST_P(PcdRoundTrip, PointsNormalsColoursScalars) {
  test::TempDir dir;
  const PointCloud c = make_cloud(300);
  write_pcd(dir.file("c.pcd"), c, GetParam());
  const PointCloud r = read_pcd(dir.file("c.pcd"));
  ASSERT_EQ(r.size(), c.size());
  EXPECT_EQ(r.points, c.points);
  EXPECT_EQ(r.normals, c.normals);
  EXPECT_EQ(r.colors, c.colors);
  ASSERT_EQ(r.scalars.size(), 2u);
  EXPECT_EQ(r.scalars[0].name, "confidence");
  EXPECT_EQ(r.scalars[0].values, c.scalars[0].values);
  EXPECT_EQ(r.scalars[1].values, c.scalars[1].values);

  PointCloud plain;
  plain.points = c.points;
  write_pcd(dir.file("p.pcd"), plain, GetParam());
  const PointCloud rp = read_pcd(dir.file("p.pcd"));
  EXPECT_EQ(rp.points, plain.points);
  EXPECT_FALSE(rp.has_colors());
  EXPECT_FALSE(rp.has_normals());
}

INSTANTIATE_TEST_SUITE_P(Formats, PcdRoundTrip, ::testing::Values(PcdFormat::kAscii, PcdFormat::kBinary),
                         [](const ::testing::TestParamInfo<PcdFormat>& p) { return p.param == PcdFormat::kAscii ? "Ascii" : "Binary"; });

TEST(Pcd, HeaderFollowsTheSpecAndRgbIsPackedAsPclDoes) {
  test::TempDir dir;
  PointCloud c;
  c.points = {{1, 2, 3}, {4, 5, 6}};
  c.colors = {Rgb{0x12, 0x34, 0x56}, Rgb{255, 0, 128}};
  c.scalars = {{"intensity", {0.5f, 1.5f}}};
  write_pcd(dir.file("b.pcd"), c, PcdFormat::kBinary);
  const std::string bin = io_detail::read_file(dir.file("b.pcd"));
  const std::string header =
      "# .PCD v0.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb intensity\nSIZE 4 4 4 4 4\n"
      "TYPE F F F F F\nCOUNT 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary\n";
  ASSERT_EQ(bin.substr(0, header.size()), header);
  ASSERT_EQ(bin.size(), header.size() + 2 * 20);
  std::uint32_t rgb = 0;
  std::memcpy(&rgb, bin.data() + header.size() + 12, 4);  // the host is little-endian like the file
  EXPECT_EQ(rgb, 0xFF123456u);

  write_pcd(dir.file("a.pcd"), c, PcdFormat::kAscii);
  const std::string ascii = io_detail::read_file(dir.file("a.pcd"));
  EXPECT_THAT(ascii, HasSubstr("TYPE F F F U F\n"));
  EXPECT_THAT(ascii, HasSubstr("DATA ascii\n1 2 3 4279383126 0.5\n4 5 6 4294901888 1.5\n"));
}

TEST(Pcd, ReadsPclStyleFilesWithPaddingMultiCountAndNaN) {
  test::TempDir dir;
  // An organised 2x2 cloud as PCL writes PointXYZRGB in ascii with a float rgb, plus a
  // multi-count descriptor field and a padding field; one point is NaN (no measurement).
  const float packed = std::bit_cast<float>(0x00FF8001u);
  char rgb_text[64];
  std::snprintf(rgb_text, sizeof(rgb_text), "%.9g", static_cast<double>(packed));
  const std::string text = std::string("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z _ rgb hist curvature\n") +
                           "SIZE 4 4 4 1 4 4 8\nTYPE F F F U F F F\nCOUNT 1 1 1 1 1 3 1\nWIDTH 2\nHEIGHT 2\n"
                           "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA ascii\n" +
                           "1 2 3 0 " + rgb_text + " 1 2 3 0.25\n" + "nan nan nan 0 " + rgb_text + " 0 0 0 0\n" +
                           "4 5 6 0 " + rgb_text + " 1 1 1 0.5\n" + "7 8 9 0 " + rgb_text + " 1 1 1 1e-3\n";
  const PointCloud c = read_pcd(dir.write("pcl.pcd", text));
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c.points[1], Eigen::Vector3f(4, 5, 6));
  ASSERT_TRUE(c.has_colors());
  EXPECT_EQ(c.colors[2], (Rgb{255, 128, 1}));
  ASSERT_EQ(c.scalars.size(), 1u);
  EXPECT_EQ(c.scalars[0].name, "curvature");
  EXPECT_EQ(c.scalars[0].values, (std::vector<float>{0.25f, 0.5f, 1e-3f}));
}

TEST(Pcd, ReadsBinaryWithUint32RgbaAndIntegerFields) {
  test::TempDir dir;
  std::string bytes =
      "VERSION .7\nFIELDS x y z rgba label\nSIZE 4 4 4 4 2\nTYPE F F F U I\nCOUNT 1 1 1 1 1\nWIDTH 1\nHEIGHT 1\n"
      "POINTS 1\nDATA binary\n";
  const float xyz[3] = {0.5f, -1.f, 2.f};
  const std::uint32_t rgba = 0x80A0B0C0u;
  const std::int16_t label = -7;
  bytes.append(reinterpret_cast<const char*>(xyz), 12);
  bytes.append(reinterpret_cast<const char*>(&rgba), 4);
  bytes.append(reinterpret_cast<const char*>(&label), 2);
  const PointCloud c = read_pcd(dir.write("rgba.pcd", bytes));
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c.points[0], Eigen::Vector3f(0.5f, -1.f, 2.f));
  EXPECT_EQ(c.colors[0], (Rgb{0xA0, 0xB0, 0xC0}));
  ASSERT_NE(c.scalar("label"), nullptr);
  EXPECT_EQ(c.scalar("label")->values[0], -7.f);
}

TEST(Pcd, Errors) {
  test::TempDir dir;
  const std::string head = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n";
  try {
    read_pcd(dir.write("comp.pcd", head + "DATA binary_compressed\n\x08\0\0\0"));
    FAIL() << "binary_compressed must be refused";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("comp.pcd"));
    EXPECT_THAT(e.what(), HasSubstr("binary_compressed"));
  }
  try {
    read_pcd(dir.write("cut.pcd", head + "DATA binary\n" + std::string(20, '\0')));
    FAIL() << "truncated data must be refused";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cut.pcd"));
    EXPECT_THAT(e.what(), HasSubstr("truncated"));
  }
  try {
    read_pcd(dir.write("bad.pcd", head + "DATA ascii\n1 2 3\n4 5\n"));
    FAIL() << "a short line must be refused";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("line 11"));
  }
  EXPECT_THROW(read_pcd(dir.write("few.pcd", head + "DATA ascii\n1 2 3\n")), IoError);
  EXPECT_THROW(read_pcd(dir.write("wh.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nHEIGHT 1\nPOINTS 2\nDATA ascii\n")),
               IoError);
  EXPECT_THROW(read_pcd(dir.write("size.pcd", "FIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n")), IoError);
  EXPECT_THROW(read_pcd(dir.write("noxyz.pcd", "FIELDS a b\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n")), IoError);
  EXPECT_THROW(read_pcd(dir.file("missing.pcd")), IoError);
  PointCloud c;
  c.points = {{0, 0, 0}};
  c.scalars = {{"rgb", {1.f}}};
  EXPECT_THROW(write_pcd(dir.file("w.pcd"), c), IoError);
}

}  // namespace
}  // namespace qdslam
