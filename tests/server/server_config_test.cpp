// ServerConfig: defaults are valid, every error names the file, the key, the value and what is
// allowed, the printed config loads back to the same config, and the slam section is the same
// SystemConfig qdslam-run reads.
#include "server/server_config.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace qdslam::server {
namespace {

std::string error_of(const std::string& yaml) {
  try {
    parse_server_config(yaml, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "no error";
}

void expect_mentions(const std::string& msg, std::initializer_list<const char*> parts) {
  for (const char* p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' missing in: " << msg;
}

TEST(ServerConfig, DefaultsAreValidAndPrintedConfigRoundTrips) {
  const ServerConfig defaults = parse_server_config("source: {path: /tmp/seq}");
  EXPECT_EQ(defaults.source.kind, "dataset");
  EXPECT_EQ(defaults.transport.topic_namespace, "qdslam");
  EXPECT_EQ(defaults.slam.densify.tau, 0.3);  // the paper's Table I, through the nested SystemConfig
  ServerConfig c = defaults;
  c.source.kind = "v4l2";
  c.source.pixel_format = "mjpeg";
  c.source.width = 1920;
  c.transport.domain_id = 42;
  c.transport.interfaces = "10.0.0.2, 127.0.0.1";
  c.output.save_cloud_on_exit = true;
  c.slam.tracking.min_tracked = 45;
  c.slam.log_level = "debug";
  const std::string text = print_server_config(c);
  const ServerConfig back = parse_server_config(text, "printed");
  EXPECT_EQ(print_server_config(back), text);
  EXPECT_EQ(back.source.pixel_format, "mjpeg");
  EXPECT_EQ(back.transport.domain_id, 42);
  EXPECT_EQ(back.slam.tracking.min_tracked, 45);
  // Every key is documented with its allowed range.
  expect_mentions(text, {"source:", "transport:", "output:", "slam:", "queue_capacity", "allowed", "reconnect_max_ms"});
}

TEST(ServerConfig, UnknownKeysAndBadValuesNameFileKeyValueAndRange) {
  expect_mentions(error_of("source: {path: x, colour: red}"), {"test.yaml", "source.colour", "allowed here", "kind"});
  expect_mentions(error_of("source: {path: x}\nbogus: 1"), {"test.yaml", "bogus"});
  expect_mentions(error_of("source: {kind: webcam, path: x}"), {"test.yaml", "source.kind", "'webcam'", "v4l2"});
  expect_mentions(error_of("source: {path: x, queue_capacity: 0}"), {"source.queue_capacity", "0", "[1, 64]"});
  expect_mentions(error_of("source: {path: x, width: wide}"), {"source.width", "'wide'", "integer"});
  expect_mentions(error_of("source: {path: x}\ntransport: {domain_id: 300}"),
                  {"transport.domain_id", "300", "[0, 232]"});
  expect_mentions(error_of("source: {path: x}\nslam: {tracking: {min_tracked: 1}}"),
                  {"slam.tracking.min_tracked", "[6, 1000]"});
  expect_mentions(error_of("source: {path: x}\noutput: {cloud_format: obj}"), {"output.cloud_format", "'obj'", "ply"});
  expect_mentions(error_of("source: [1, 2]"), {"source", "mapping"});
  expect_mentions(error_of("source: {path: x"), {"test.yaml", "YAML"});
}

TEST(ServerConfig, CrossFieldChecks) {
  expect_mentions(error_of("source: {kind: dataset}"), {"test.yaml", "source.path", "dataset"});
  expect_mentions(error_of("source: {kind: v4l2, device: ''}"), {"source.device"});
  expect_mentions(error_of("source: {kind: v4l2, reconnect_initial_ms: 5000, reconnect_max_ms: 1000}"),
                  {"source.reconnect_initial_ms", "5000", "source.reconnect_max_ms", "1000"});
  for (const char* ns : {"'/abs'", "'a//b'", "'9lives'", "'has space'", "''", "'end/'"}) {
    expect_mentions(error_of(std::string("source: {path: x}\ntransport: {namespace: ") + ns + "}"),
                    {"transport.namespace", "ROS 2"});
  }
  EXPECT_EQ(error_of("source: {path: x}\ntransport: {namespace: or_3/scope_1}"), "no error");
  expect_mentions(error_of("source: {path: x}\ntransport: {profile: p}"), {"transport.profile", "profile_file"});
  // v4l2 / libcamera do not need a path.
  EXPECT_EQ(error_of("source: {kind: libcamera}"), "no error");
  // Sequential mapping makes tracking wait: only for recordings read as fast as possible.
  expect_mentions(error_of("source: {kind: v4l2}\npipeline: {mapping: sequential}"),
                  {"pipeline.mapping", "sequential", "fast", "v4l2"});
  expect_mentions(error_of("source: {path: x}\npipeline: {mapping: sequential}"), {"pipeline.mapping", "realtime"});
  EXPECT_EQ(error_of("source: {path: x, pace: fast}\npipeline: {mapping: sequential}"), "no error");
}

TEST(ServerConfig, LoadsFilesAndNamesMissingOnes) {
  const auto dir = std::filesystem::temp_directory_path() / ("qdslam_server_cfg_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "s.yaml").string();
  std::ofstream(path) << "source:\n  kind: video\n  path: /tmp/a.mp4\n  pace: fast\n";
  const ServerConfig c = load_server_config(path);
  EXPECT_EQ(c.source.kind, "video");
  EXPECT_EQ(c.source.pace, "fast");
  try {
    load_server_config((dir / "missing.yaml").string());
    ADD_FAILURE() << "no error for a missing file";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.yaml"), std::string::npos);
  }
  std::filesystem::remove_all(dir);
}

TEST(ServerConfig, ShippedConfigsLoad) {
  for (const char* f : {"config/server.yaml", "config/demo.yaml"}) {
    const std::string path = std::string(QDSLAM_SOURCE_DIR) + "/" + f;
    EXPECT_NO_THROW(load_server_config(path)) << path;
  }
  const ServerConfig laparoscope = load_server_config(std::string(QDSLAM_SOURCE_DIR) + "/config/server.yaml");
  EXPECT_EQ(laparoscope.source.kind, "v4l2");
  EXPECT_FALSE(laparoscope.integrations.openigtlink.enabled);
  const ServerConfig demo = load_server_config(std::string(QDSLAM_SOURCE_DIR) + "/config/demo.yaml");
  EXPECT_TRUE(demo.integrations.openigtlink.enabled);
  EXPECT_EQ(demo.integrations.openigtlink.bind, "127.0.0.1");
  EXPECT_FALSE(ServerConfig{}.integrations.openigtlink.enabled) << "off by default";
}

TEST(ServerConfig, OpenIgtlinkKeysAreChecked) {
  const std::string base = "source:\n  path: /data/sweep\n";
  const auto error = [&](const std::string& yaml) {
    try {
      parse_server_config(base + yaml);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error("integrations:\n  openigtlink:\n    port: 70000\n").find("integrations.openigtlink.port"),
            std::string::npos);
  EXPECT_NE(error("integrations:\n  openigtlink:\n    pose_device: ThisNameIsFarTooLongForIgtl\n")
                .find("integrations.openigtlink.pose_device"),
            std::string::npos);
  EXPECT_NE(error("integrations:\n  openigtlink:\n    sparse_device: DenseCloud\n").find("three different names"),
            std::string::npos);
  EXPECT_NE(error("integrations:\n  openigtlink:\n    colour: red\n").find("colour"), std::string::npos);
  const ServerConfig ok = parse_server_config(base + "integrations:\n  openigtlink:\n    enabled: true\n    port: 0\n");
  EXPECT_TRUE(ok.integrations.openigtlink.enabled);
  EXPECT_EQ(ok.integrations.openigtlink.port, 0);
}

TEST(ServerConfig, SplitList) {
  EXPECT_EQ(split_list(""), std::vector<std::string>{});
  EXPECT_EQ(split_list(" 127.0.0.1 ,, 10.0.0.1,"), (std::vector<std::string>{"127.0.0.1", "10.0.0.1"}));
}

}  // namespace
}  // namespace qdslam::server
