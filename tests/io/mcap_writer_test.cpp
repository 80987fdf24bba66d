// MCAP recordings: a file with every message type is read back by an independent reader
// (@mcap/core with the ROS 2 CDR decoder of Foxglove, run by node: tests/mcap/validate.mjs), which
// checks the chunks' CRCs, the summary, the index and every message against its schema; a byte
// flipped in a chunk is caught; misuse and unwritable paths are named.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/io/mcap_recording.hpp"
#include "integration/run_program.hpp"

namespace qdslam {
namespace {

using testing::run_program;
using testing::TempDir;

const std::string kValidator = std::string(QDSLAM_SOURCE_DIR) + "/tests/mcap/validate.mjs";

nlohmann::json validate(const std::string& file, int* exit_code = nullptr) {
  const auto r = run_program("node", testing::quote(kValidator) + " " + testing::quote(file));
  if (exit_code) *exit_code = r.exit_code;
  // stdout is the report; node_modules missing or another failure leaves no JSON (stderr says why).
  const auto brace = r.output.find('{');
  if (brace == std::string::npos) {
    ADD_FAILURE() << "validator gave no report (is tests/mcap installed? npm ci --prefix tests/mcap):\n" << r.output;
    return {};
  }
  return nlohmann::json::parse(r.output.substr(brace), nullptr, false);
}

PointCloud test_cloud(std::size_t n) {
  PointCloud c;
  ScalarField confidence{"confidence", {}};
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.points.emplace_back(f, 2.0f * f, -f);
    c.colors.push_back({static_cast<std::uint8_t>(i % 256), 20, 30});
    c.normals.emplace_back(0.0f, 0.0f, 1.0f);
    confidence.values.push_back(0.5f);
  }
  c.scalars.push_back(std::move(confidence));
  return c;
}

// A session: 300 poses at 30 Hz, the keyframe path, both clouds and a status.
void write_session(const std::string& path, McapWriterOptions options) {
  McapRecording rec(path, "qdslam", options);
  Trajectory keyframes;
  for (int i = 0; i < 300; ++i) {
    SE3d T = SE3d::Identity();
    T.translation() = Eigen::Vector3d(0.001 * i, 0.0, 0.0);
    T.linear() = Eigen::AngleAxisd(0.01 * i, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const double t = 100.0 + i / 30.0;
    rec.pose(t, T);
    if (i % 30 == 0) keyframes.push_back({t, T});
  }
  rec.keyframes(110.0, keyframes);
  rec.sparse_map(110.0, test_cloud(500));
  rec.dense_cloud(110.0, test_cloud(20000));
  ros2::StatusFields st;
  st.stamp = 110.0;
  st.frame = "map";
  st.tracking_state = "OK";
  st.stages.push_back({"tracking", 8.5, 14.25, 1, 4, 1000, 3});
  st.keyframes = 10;
  st.dense_points = 20000;
  st.dense_agreement = 0.875;
  st.map_id = 4;
  st.maps = 2;
  st.maps_merged = 1;
  st.loops_closed = 3;
  rec.status(st);
  rec.close();
  EXPECT_EQ(rec.messages(), 604u);
}

std::map<std::string, int> counts(const nlohmann::json& report) {
  std::map<std::string, int> c;
  for (const auto& ch : report["channels"]) c[ch["topic"].get<std::string>()] = ch["count"].get<int>();
  return c;
}

TEST(McapWriter, AnIndependentReaderDecodesEveryMessage) {
  TempDir dir;
  McapWriterOptions o;
  o.chunk_size = 64 * 1024;  // several chunks
  write_session(dir.str("session.mcap"), o);
  int code = -1;
  const nlohmann::json r = validate(dir.str("session.mcap"), &code);
  ASSERT_FALSE(r.is_discarded());
  EXPECT_EQ(code, 0) << r.dump(2);
  EXPECT_TRUE(r["ok"].get<bool>()) << r["errors"].dump(2);
  EXPECT_EQ(r["profile"], "ros2");
  EXPECT_GT(r["chunks"].get<int>(), 1);
  EXPECT_EQ(r["compression"], nlohmann::json::array({"zstd"}));
  EXPECT_EQ(r["statistics"]["messageCount"].get<int>(), 604);
  EXPECT_EQ(r["statistics"]["messageStartTime"], "100000000000");
  const std::map<std::string, int> expected = {{"/qdslam/camera_pose", 300}, {"/tf", 300},
                                               {"/qdslam/keyframes", 1},     {"/qdslam/sparse_map", 1},
                                               {"/qdslam/dense_cloud", 1},   {"/qdslam/status", 1}};
  EXPECT_EQ(counts(r), expected);
  // Decoded field by field as a ROS 2 subscriber would.
  const auto& first = r["first"];
  EXPECT_EQ(first["/tf"]["transforms"][0]["child_frame_id"], "camera");
  EXPECT_EQ(first["/tf"]["transforms"][0]["header"]["frame_id"], "map");
  EXPECT_EQ(first["/qdslam/camera_pose"]["header"]["stamp"]["sec"], 100);
  EXPECT_DOUBLE_EQ(first["/qdslam/camera_pose"]["pose"]["orientation"]["w"].get<double>(), 1.0);
  EXPECT_EQ(first["/qdslam/keyframes"]["poses"]["length"], 10);
  EXPECT_EQ(first["/qdslam/dense_cloud"]["width"], 20000);
  EXPECT_EQ(first["/qdslam/dense_cloud"]["point_step"], 32);  // x y z rgb, normal, confidence
  EXPECT_EQ(first["/qdslam/status"]["tracking_state"], "OK");
  EXPECT_EQ(first["/qdslam/status"]["stages"][0]["name"], "tracking");
  EXPECT_DOUBLE_EQ(first["/qdslam/status"]["dense_agreement"].get<double>(), 0.875);
  // The atlas's fields, after the doubles: decoded at their aligned offsets.
  EXPECT_EQ(first["/qdslam/status"]["map_id"], "4");  // a uint64: a BigInt, printed as a string
  EXPECT_EQ(first["/qdslam/status"]["maps"], 2);
  EXPECT_EQ(first["/qdslam/status"]["maps_in_atlas"], 0);
  EXPECT_EQ(first["/qdslam/status"]["maps_merged"], 1);
  EXPECT_EQ(first["/qdslam/status"]["loops_closed"], 3);
}

TEST(McapWriter, UncompressedChunksAreReadToo) {
  TempDir dir;
  McapWriterOptions o;
  o.compression = McapCompression::kNone;
  write_session(dir.str("plain.mcap"), o);
  const nlohmann::json r = validate(dir.str("plain.mcap"));
  ASSERT_FALSE(r.is_discarded());
  EXPECT_TRUE(r["ok"].get<bool>()) << r["errors"].dump(2);
  EXPECT_EQ(r["compression"], nlohmann::json::array({""}));
}

TEST(McapWriter, AFlippedByteInAChunkIsCaught) {
  TempDir dir;
  McapWriterOptions o;
  o.compression = McapCompression::kNone;  // so that the flipped byte is a message byte, not zstd framing
  write_session(dir.str("bad.mcap"), o);
  std::vector<char> bytes;
  {
    std::ifstream in(dir.str("bad.mcap"), std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  ASSERT_GT(bytes.size(), 100000u);
  bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 0x5a);
  std::ofstream(dir.str("bad.mcap"), std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  int code = -1;
  const nlohmann::json r = validate(dir.str("bad.mcap"), &code);
  EXPECT_EQ(code, 1);
  ASSERT_FALSE(r.is_discarded());
  EXPECT_FALSE(r["ok"].get<bool>());
}

TEST(McapWriter, MisuseAndUnwritablePathsAreNamed) {
  TempDir dir;
  try {
    McapWriter w("/nonexistent/dir/x.mcap");
    FAIL() << "an unwritable path was accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/x.mcap"), std::string::npos) << e.what();
  }
  McapWriter w(dir.str("w.mcap"));
  const std::uint16_t s = w.add_schema("std_msgs/msg/String", "ros2msg", "string data\n");
  EXPECT_EQ(s, 1);
  EXPECT_THROW(w.add_channel(7, "/t", "cdr"), InputError);
  const std::uint16_t c = w.add_channel(s, "/t", "cdr");
  const std::vector<std::uint8_t> msg = {0, 1, 0, 0, 3, 0, 0, 0, 'h', 'i', 0};
  EXPECT_THROW(w.write(static_cast<std::uint16_t>(c + 1), 1, 1, msg), InputError);
  w.write(c, 1, 1, msg);
  w.close();
  w.close();  // idempotent
  EXPECT_THROW(w.write(c, 2, 2, msg), InputError);
  const nlohmann::json r = validate(dir.str("w.mcap"));
  ASSERT_FALSE(r.is_discarded());
  EXPECT_TRUE(r["ok"].get<bool>()) << r["errors"].dump(2);
  EXPECT_EQ(r["first"]["/t"]["data"], "hi");
}

}  // namespace
}  // namespace qdslam
