// PLY writer/reader: round trips in both encodings, hand-written files from other tools'
// conventions (extra elements, double/uchar/ushort properties, big-endian data), and the
// errors for malformed files.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>

#include "core/base/error.hpp"
#include "core/io/io_util.hpp"
#include "core/io/ply.hpp"
#include "temp_dir.hpp"

namespace qdslam {
namespace {

using ::testing::HasSubstr;

PointCloud make_cloud(std::size_t n, bool normals, bool colors, int scalars, unsigned seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-100.f, 100.f);
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    c.points.emplace_back(u(rng), u(rng), u(rng) * 1e-3f);
    if (normals) c.normals.push_back(Eigen::Vector3f(u(rng), u(rng), u(rng)).normalized());
    if (colors) c.colors.push_back({static_cast<std::uint8_t>(i % 256), static_cast<std::uint8_t>((i * 7) % 256),
                                    static_cast<std::uint8_t>(255 - i % 256)});
  }
  for (int s = 0; s < scalars; ++s) {
    ScalarField f{"field" + std::to_string(s), {}};
    for (std::size_t i = 0; i < n; ++i) f.values.push_back(u(rng) * static_cast<float>(s + 1));
    c.scalars.push_back(f);
  }
  return c;
}

void expect_same(const PointCloud& a, const PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.normals.size(), b.normals.size());
  ASSERT_EQ(a.colors.size(), b.colors.size());
  ASSERT_EQ(a.scalars.size(), b.scalars.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a.points[i], b.points[i]) << "point " << i;
    if (a.has_normals()) {
      ASSERT_EQ(a.normals[i], b.normals[i]) << "normal " << i;
    }
    if (a.has_colors()) {
      ASSERT_EQ(a.colors[i], b.colors[i]) << "colour " << i;
    }
  }
  for (std::size_t s = 0; s < a.scalars.size(); ++s) {
    EXPECT_EQ(a.scalars[s].name, b.scalars[s].name);
    EXPECT_EQ(a.scalars[s].values, b.scalars[s].values);
  }
}

class PlyRoundTrip : public ::testing::TestWithParam<PlyFormat> {};

TEST_P(PlyRoundTrip, CloudWithEverything) {
  test::TempDir dir;
  const PointCloud c = make_cloud(500, true, true, 2);
  write_ply(dir.file("c.ply"), c, GetParam());
  expect_same(c, read_ply_cloud(dir.file("c.ply")));
}

TEST_P(PlyRoundTrip, PlainAndEmptyClouds) {
  test::TempDir dir;
  const PointCloud plain = make_cloud(37, false, false, 0);
  write_ply(dir.file("p.ply"), plain, GetParam());
  expect_same(plain, read_ply_cloud(dir.file("p.ply")));
  write_ply(dir.file("e.ply"), PointCloud{}, GetParam());
  EXPECT_TRUE(read_ply_cloud(dir.file("e.ply")).empty());
}

TEST_P(PlyRoundTrip, MeshWithAttributes) {
  test::TempDir dir;
  TriangleMesh m;
  for (int i = 0; i < 20; ++i) {
    m.vertices.emplace_back(i * 0.5, -i * 0.25, 3.0 + i);  // exactly representable as float
    m.normals.emplace_back(0.f, 0.f, 1.f);
    m.colors.push_back({static_cast<std::uint8_t>(i), 10, 200});
  }
  m.scalars.push_back({"views", std::vector<float>(20, 3.f)});
  for (int i = 0; i + 2 < 20; ++i) m.faces.emplace_back(i, i + 1, i + 2);
  write_ply(dir.file("m.ply"), m, GetParam());
  const TriangleMesh r = read_ply_mesh(dir.file("m.ply"));
  EXPECT_EQ(r.vertices, m.vertices);
  EXPECT_EQ(r.faces, m.faces);
  EXPECT_EQ(r.normals, m.normals);
  EXPECT_EQ(r.colors, m.colors);
  ASSERT_NE(r.scalar("views"), nullptr);
  EXPECT_EQ(r.scalar("views")->values, m.scalars[0].values);
  // A cloud reader takes the vertices of a mesh file.
  EXPECT_EQ(read_ply_cloud(dir.file("m.ply")).size(), 20u);
}

INSTANTIATE_TEST_SUITE_P(Formats, PlyRoundTrip, ::testing::Values(PlyFormat::kAscii, PlyFormat::kBinary),
                         [](const ::testing::TestParamInfo<PlyFormat>& p) { return p.param == PlyFormat::kAscii ? "Ascii" : "Binary"; });

TEST(Ply, HeaderDeclaresTheAgreedProperties) {
  test::TempDir dir;
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.faces = {{0, 1, 2}};
  m.colors = {Rgb{1, 2, 3}, Rgb{4, 5, 6}, Rgb{7, 8, 9}};
  m.scalars.push_back({"confidence", {0.1f, 0.2f, 0.3f}});
  write_ply(dir.file("m.ply"), m, PlyFormat::kBinary);
  const std::string text = io_detail::read_file(dir.file("m.ply"));
  const std::string header = text.substr(0, text.find("end_header") + 11);
  EXPECT_EQ(header,
            "ply\nformat binary_little_endian 1.0\ncomment qdslam\nelement vertex 3\n"
            "property float x\nproperty float y\nproperty float z\n"
            "property uchar red\nproperty uchar green\nproperty uchar blue\n"
            "property float confidence\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n");
  EXPECT_EQ(text.size(), header.size() + 3 * (12 + 3 + 4) + 13);
}

TEST(Ply, ReadsForeignAsciiWithExtraElementsAndTypes) {
  test::TempDir dir;
  const std::string path = dir.write("foreign.ply",
                                     "ply\r\n"
                                     "format ascii 1.0\r\n"
                                     "comment written by hand\r\n"
                                     "obj_info some tool\r\n"
                                     "element camera 1\r\n"
                                     "property float view_px\r\n"
                                     "property list uchar float params\r\n"
                                     "element vertex 3\r\n"
                                     "property double x\r\n"
                                     "property double y\r\n"
                                     "property double z\r\n"
                                     "property float32 normal_x\r\n"
                                     "property float32 normal_y\r\n"
                                     "property float32 normal_z\r\n"
                                     "property uint8 r\r\n"
                                     "property uint8 g\r\n"
                                     "property uint8 b\r\n"
                                     "property ushort intensity\r\n"
                                     "property list uchar int neighbours\r\n"
                                     "element face 2\r\n"
                                     "property uchar flags\r\n"
                                     "property list int32 uint32 vertex_index\r\n"
                                     "element material 1\r\n"
                                     "property char id\r\n"
                                     "end_header\r\n"
                                     "1.5 3 0.25 0.5 0.75\r\n"
                                     "1.25 -2.5 1e3 0 0 1 255 128 0 65535 2 1 2\r\n"
                                     "0 0 0 1 0 0 0 0 0 7 0\r\n"
                                     "\r\n"
                                     "-1 2 3 0 1 0 10 20 30 0 1 0\r\n"
                                     "0 4 0 1 2 1\r\n"
                                     "1 3 2 1 0\r\n"
                                     "-3\r\n");
  const PointCloud c = read_ply_cloud(path);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c.points[0], Eigen::Vector3f(1.25f, -2.5f, 1000.f));
  EXPECT_EQ(c.points[2], Eigen::Vector3f(-1.f, 2.f, 3.f));
  ASSERT_TRUE(c.has_normals());
  EXPECT_EQ(c.normals[2], Eigen::Vector3f(0.f, 1.f, 0.f));
  ASSERT_TRUE(c.has_colors());
  EXPECT_EQ(c.colors[0], (Rgb{255, 128, 0}));
  EXPECT_EQ(c.colors[2], (Rgb{10, 20, 30}));
  ASSERT_EQ(c.scalars.size(), 1u);
  EXPECT_EQ(c.scalars[0].name, "intensity");
  EXPECT_EQ(c.scalars[0].values, (std::vector<float>{65535.f, 7.f, 0.f}));

  const TriangleMesh m = read_ply_mesh(path);
  ASSERT_EQ(m.faces.size(), 3u);  // a quad fanned into two triangles + one triangle
  EXPECT_EQ(m.faces[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(m.faces[1], Eigen::Vector3i(0, 2, 1));
  EXPECT_EQ(m.faces[2], Eigen::Vector3i(2, 1, 0));
  EXPECT_EQ(m.vertices[1], Eigen::Vector3d(0, 0, 0));
}

TEST(Ply, FloatColoursAreScaledFrom0To1) {
  test::TempDir dir;
  const std::string path = dir.write("fc.ply",
                                     "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                                     "property float z\nproperty float red\nproperty float green\nproperty float blue\n"
                                     "end_header\n0 0 0 1 0.5 0\n1 1 1 0 0.2 1.5\n");
  const PointCloud c = read_ply_cloud(path);
  ASSERT_TRUE(c.has_colors());
  EXPECT_EQ(c.colors[0], (Rgb{255, 128, 0}));
  EXPECT_EQ(c.colors[1], (Rgb{0, 51, 255}));
  EXPECT_TRUE(c.scalars.empty());
}

template <class T>
void put_be(std::string& out, T v) {
  auto u = std::bit_cast<std::conditional_t<sizeof(T) == 4, std::uint32_t,
                                            std::conditional_t<sizeof(T) == 8, std::uint64_t, std::uint8_t>>>(v);
  for (int i = static_cast<int>(sizeof(T)) - 1; i >= 0; --i) out += static_cast<char>((u >> (8 * i)) & 0xFF);
}

TEST(Ply, ReadsBigEndianBinary) {
  test::TempDir dir;
  std::string bytes =
      "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "property double quality\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const float xyz[3][3] = {{1.5f, -2.f, 3.25f}, {100.f, 0.f, -0.125f}, {7.f, 8.f, 9.f}};
  for (int i = 0; i < 3; ++i) {
    for (float v : xyz[i]) put_be(bytes, v);
    put_be(bytes, 0.5 * i + 0.25);
    for (std::uint8_t c : {static_cast<std::uint8_t>(10 * i), std::uint8_t{200}, std::uint8_t{3}}) put_be(bytes, c);
  }
  put_be(bytes, std::uint8_t{3});
  for (std::int32_t idx : {2, 0, 1}) put_be(bytes, idx);
  const std::string path = dir.write("be.ply", bytes);
  const TriangleMesh m = read_ply_mesh(path);
  ASSERT_EQ(m.vertices.size(), 3u);
  EXPECT_EQ(m.vertices[0], Eigen::Vector3d(1.5, -2, 3.25));
  EXPECT_EQ(m.vertices[1], Eigen::Vector3d(100, 0, -0.125));
  ASSERT_EQ(m.faces.size(), 1u);
  EXPECT_EQ(m.faces[0], Eigen::Vector3i(2, 0, 1));
  ASSERT_NE(m.scalar("quality"), nullptr);
  EXPECT_EQ(m.scalar("quality")->values, (std::vector<float>{0.25f, 0.75f, 1.25f}));
  EXPECT_EQ(m.colors[2], (Rgb{20, 200, 3}));
}

TEST(Ply, TruncatedBinaryIsAnErrorNamingTheFile) {
  test::TempDir dir;
  write_ply(dir.file("full.ply"), make_cloud(100, true, false, 1), PlyFormat::kBinary);
  std::string bytes = io_detail::read_file(dir.file("full.ply"));
  bytes.resize(bytes.size() - 10);
  const std::string path = dir.write("cut.ply", bytes);
  try {
    read_ply_cloud(path);
    FAIL() << "no error for a truncated file";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cut.ply"));
    EXPECT_THAT(e.what(), HasSubstr("truncated"));
  }
  // Truncated in the middle of a face list, read as a mesh.
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.faces = {{0, 1, 2}, {2, 1, 0}};
  write_ply(dir.file("mesh.ply"), m, PlyFormat::kBinary);
  bytes = io_detail::read_file(dir.file("mesh.ply"));
  bytes.resize(bytes.size() - 3);
  const std::string mesh_path = dir.write("cutmesh.ply", bytes);
  EXPECT_THROW(read_ply_mesh(mesh_path), IoError);
  EXPECT_THROW(read_ply_cloud(mesh_path), IoError);
}

TEST(Ply, BadFaceIndexNamesFaceVertexAndCount) {
  test::TempDir dir;
  const std::string path = dir.write("badface.ply",
                                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                     "property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
                                     "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 900\n");
  try {
    read_ply_mesh(path);
    FAIL() << "no error for a bad face index";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("badface.ply"));
    EXPECT_THAT(e.what(), HasSubstr("face 1 references vertex 900 but there are 3 vertices"));
  }
  // The cloud reader ignores faces.
  EXPECT_EQ(read_ply_cloud(path).size(), 3u);
}

TEST(Ply, MalformedAsciiErrorsGiveLineNumbers) {
  test::TempDir dir;
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  auto message = [&](const std::string& name, const std::string& body) -> std::string {
    try {
      read_ply_cloud(dir.write(name, head + body));
    } catch (const IoError& e) {
      return e.what();
    }
    return "no error";
  };
  EXPECT_THAT(message("few.ply", "0 0 0\n1 2\n"), HasSubstr("line 9"));
  EXPECT_THAT(message("many.ply", "0 0 0 4\n1 2 3\n"), HasSubstr("line 8"));
  EXPECT_THAT(message("nan.ply", "0 0 0\n1 nan 3\n"), HasSubstr("vertex 1 has a non-finite coordinate"));
  EXPECT_THAT(message("word.ply", "0 0 0\n1 x 3\n"), HasSubstr("'x' is not a number"));
  EXPECT_THAT(message("short.ply", "0 0 0\n"), HasSubstr("counts do not match"));
  EXPECT_THAT(message("long.ply", "0 0 0\n1 1 1\n2 2 2\n"), HasSubstr("counts do not match"));
  EXPECT_THAT(message("long.ply", "0 0 0\n1 1 1\n2 2 2\n"), HasSubstr("long.ply"));
}

TEST(Ply, MalformedHeadersAndMissingFiles) {
  test::TempDir dir;
  EXPECT_THROW(read_ply_cloud(dir.file("missing.ply")), IoError);
  EXPECT_THROW(read_ply_cloud(dir.write("nomagic.ply", "format ascii 1.0\nend_header\n")), IoError);
  EXPECT_THROW(read_ply_cloud(dir.write("type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float33 x\nend_header\n0\n")),
               IoError);
  EXPECT_THROW(read_ply_cloud(dir.write("noend.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n")), IoError);
  EXPECT_THROW(read_ply_cloud(dir.write("noxyz.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n")),
               IoError);
  // A huge declared count is rejected before any allocation.
  EXPECT_THROW(read_ply_cloud(dir.write("huge.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000000\n"
                                                    "property float x\nproperty float y\nproperty float z\nend_header\n")),
               IoError);
  write_ply(dir.file("cloud.ply"), make_cloud(5, false, false, 0));
  try {
    read_ply_mesh(dir.file("cloud.ply"));
    FAIL() << "a mesh read of a cloud file must fail";
  } catch (const IoError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cloud.ply"));
  }
}

TEST(Ply, WriterRejectsInconsistentInput) {
  test::TempDir dir;
  PointCloud c = make_cloud(4, false, false, 0);
  c.scalars.push_back({"w", {1.f, 2.f}});
  EXPECT_THROW(write_ply(dir.file("a.ply"), c), IoError);
  c.scalars = {{"red", {1, 2, 3, 4}}};
  EXPECT_THROW(write_ply(dir.file("b.ply"), c), IoError);
  c.scalars = {{"has space", {1, 2, 3, 4}}};
  EXPECT_THROW(write_ply(dir.file("c.ply"), c), IoError);
  c.scalars.clear();
  c.points[2].x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(write_ply(dir.file("d.ply"), c), IoError);
  TriangleMesh m;
  m.vertices = {{0, 0, 0}};
  m.faces = {{0, 0, 1}};
  EXPECT_THROW(write_ply(dir.file("e.ply"), m), IoError);
  EXPECT_THROW(write_ply((dir.path() / "no" / "such" / "dir.ply").string(), make_cloud(3, false, false, 0)), IoError);
}

TEST(Ply, MillionPointBinaryRoundTrip) {
  test::TempDir dir;
  const PointCloud c = make_cloud(1'000'000, true, true, 1, 3);
  write_ply(dir.file("big.ply"), c, PlyFormat::kBinary);
  const PointCloud r = read_ply_cloud(dir.file("big.ply"));
  ASSERT_EQ(r.size(), c.size());
  EXPECT_EQ(r.points.back(), c.points.back());
  EXPECT_EQ(r.colors[123456], c.colors[123456]);
  EXPECT_EQ(r.scalars[0].values[999999], c.scalars[0].values[999999]);
}

}  // namespace
}  // namespace qdslam
