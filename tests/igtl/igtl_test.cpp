// The OpenIGTLink endpoint, read by a client built on the OpenIGTLink library alone
// (server/bench/igtl_library_client.hpp): poses with correct matrices and none lost, clouds with their point counts
// and colours, images, the tracking state; a client sending garbage is dropped while the others
// go on; a client that stops reading is disconnected and never holds up the publisher; a client
// that connects late gets the newest clouds; and the whole server pipeline on the synthetic
// sequence. Run inside a private network namespace (CTest launcher run_in_netns.sh).
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <unistd.h>

#include <random>

#include "core/dense/plugin_registry.hpp"
#include "server/bench/igtl_library_client.hpp"
#include "server/integrations/igtl_messages.hpp"
#include "server/integrations/igtl_server.hpp"
#include "server/integrations/igtl_sink.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/server_test_util.hpp"
#include "server/sources/source_factory.hpp"

namespace qdslam::server {
namespace {

using namespace std::chrono_literals;
using IgtlClient = IgtlLibraryClient;

OpenIgtlinkConfig local_config() {
  OpenIgtlinkConfig c;
  c.enabled = true;
  c.bind = "127.0.0.1";
  c.port = 0;  // any free port
  c.send_timeout_ms = 500;
  return c;
}

SE3d pose(int i) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.01 * i, Eigen::Vector3d(0.2, 1.0, 0.3).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.5 * i, -0.25 * i, 10.0 + 0.1 * i);
  return T;
}

std::shared_ptr<PointCloud> cloud(std::size_t n, bool coloured) {
  auto c = std::make_shared<PointCloud>();
  for (std::size_t i = 0; i < n; ++i) {
    c->points.emplace_back(static_cast<float>(i), 2.0f * static_cast<float>(i % 100), 50.0f);
    if (coloured) c->colors.push_back(Rgb{static_cast<std::uint8_t>(i % 256), 128, 255});
  }
  return c;
}

TEST(IgtlMessages, ThinningKeepsTheBudgetAndGarbageHeadersAreNamed) {
  const igtl_wire::Bytes b = igtl_wire::pack_points("Dense", 1.0, *cloud(1000, false), 300);
  ASSERT_GT(b->size(), igtl_wire::kHeaderBytes);
  const igtl_wire::HeaderCheck ok = igtl_wire::check_header(b->data(), 1u << 30);
  ASSERT_TRUE(ok.header) << ok.error;
  EXPECT_EQ(ok.header->type, "POLYDATA");
  EXPECT_EQ(ok.header->device, "Dense");
  EXPECT_EQ(ok.header->body_size, b->size() - igtl_wire::kHeaderBytes);
  // 1000 points by a stride of 4: 250, within the budget of 300.
  EXPECT_EQ(igtl_wire::pack_points("Dense", 1.0, *cloud(1000, false), 300)->size(),
            igtl_wire::pack_points("Dense", 1.0, *cloud(250, false))->size());

  std::array<std::uint8_t, igtl_wire::kHeaderBytes> junk{};
  junk.fill(0x41);  // version 0x4141
  EXPECT_NE(igtl_wire::check_header(junk.data(), 1u << 30).error.find("protocol version"), std::string::npos);
  std::array<std::uint8_t, igtl_wire::kHeaderBytes> lower = {};
  std::copy(b->begin(), b->begin() + igtl_wire::kHeaderBytes, lower.begin());
  lower[2] = 'p';  // "pOLYDATA"
  EXPECT_NE(igtl_wire::check_header(lower.data(), 1u << 30).error.find("type name"), std::string::npos);
  EXPECT_NE(igtl_wire::check_header(b->data(), 16).error.find("at most 16"), std::string::npos);
}

TEST(IgtlServer, EveryPoseArrivesWithItsMatrixAndCloudsWithTheirPoints) {
  IgtlServer server(local_config());
  IgtlClient client;
  ASSERT_TRUE(client.connect(server.port()));
  ASSERT_TRUE(poll_until([&] { return server.clients() == 1; }));

  // In bursts of 50, each read before the next: within the 64 a client's pose lane holds, so none
  // is dropped however slowly the client's thread runs (a faster burst drops the oldest, by design).
  constexpr int kPoses = 300;
  for (int i = 0; i < kPoses; ++i) {
    server.publish_pose(100.0 + i / 30.0, pose(i));
    if ((i + 1) % 50 == 0) {
      ASSERT_TRUE(
          client.wait_for([&](const Received& r) { return r.transforms.size() == static_cast<std::size_t>(i + 1); }));
    }
  }
  server.publish_dense_cloud(5.0, cloud(5000, true));
  server.publish_sparse_map(5.0, cloud(700, false));
  Trajectory path;
  for (int i = 0; i < 12; ++i) path.push_back({1.0 * i, pose(i)});
  server.publish_path(5.0, path);
  cv::Mat frame(240, 320, CV_8UC3, cv::Scalar(10, 20, 30));  // BGR
  server.publish_frame(5.0, frame);
  server.publish_state(6.0, "OK", "tracking with 120 landmarks");
  ASSERT_TRUE(server.flush(20s));
  ASSERT_TRUE(client.wait_for([](const Received& r) {
    return r.transforms.size() >= 300 && r.clouds.size() == 3 && r.count.count("IMAGE") && r.count.count("STATUS");
  }));
  const Received r = client.copy();
  EXPECT_EQ(r.crc_failures, 0);
  ASSERT_EQ(r.transforms.size(), static_cast<std::size_t>(kPoses)) << "none dropped";
  for (int i = 0; i < kPoses; i += 37) {
    const Eigen::Matrix4d M = pose(i).matrix();
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) EXPECT_NEAR(r.transforms[static_cast<std::size_t>(i)][4 * a + b], M(a, b), 1e-5);
    EXPECT_NEAR(r.transform_stamps[static_cast<std::size_t>(i)], 100.0 + i / 30.0, 1e-6);
  }
  const auto& dense = r.clouds.at("DenseCloud");
  EXPECT_EQ(dense.points, 5000);
  EXPECT_EQ(dense.vertices, 5000);
  ASSERT_TRUE(dense.has_colour);
  EXPECT_FLOAT_EQ(dense.first[3][0], 3.0f);
  EXPECT_FLOAT_EQ(dense.first[3][1], 6.0f);
  EXPECT_NEAR(dense.colours[3][0], 3.0 / 255.0, 1e-6);
  EXPECT_NEAR(dense.colours[3][2], 1.0, 1e-6);
  EXPECT_EQ(r.clouds.at("SparseMap").points, 700);
  EXPECT_FALSE(r.clouds.at("SparseMap").has_colour);
  EXPECT_EQ(r.clouds.at("KeyframePath").points, 12);
  EXPECT_EQ(r.clouds.at("KeyframePath").lines, 1);
  EXPECT_EQ(r.image_width, 160);  // image_scale 0.5
  EXPECT_EQ(r.image_height, 120);
  EXPECT_EQ(r.image_components, 3);
  EXPECT_EQ(r.image_first_pixel, (std::array<unsigned char, 3>{30, 20, 10})) << "RGB on the wire";
  EXPECT_EQ(r.last_status_code, 1);
  EXPECT_NE(r.last_string.find("OK: tracking with 120 landmarks"), std::string::npos) << r.last_string;
  const transport::StageStatus st = server.status();
  EXPECT_EQ(st.name, "openigtlink");
  EXPECT_GE(st.processed, static_cast<std::uint64_t>(kPoses + 6)) << "every message written is counted";
  EXPECT_EQ(st.queue_depth, 1u);
  EXPECT_EQ(st.queue_capacity, 8u);
}

TEST(IgtlServer, AClientSendingGarbageIsDroppedAndTheOthersGoOn) {
  IgtlServer server(local_config());
  IgtlClient good;
  ASSERT_TRUE(good.connect(server.port()));
  const int bad = connect_raw_peer(server.port());
  ASSERT_GE(bad, 0);
  ASSERT_TRUE(poll_until([&] { return server.clients() == 2; }));
  std::mt19937 rng(5);
  std::vector<std::uint8_t> junk(4096);
  for (auto& b : junk) b = static_cast<std::uint8_t>(rng());
  ASSERT_EQ(::send(bad, junk.data(), junk.size(), MSG_NOSIGNAL), static_cast<ssize_t>(junk.size()));
  ASSERT_TRUE(poll_until([&] { return server.clients_dropped() == 1 && server.clients() == 1; }));
  EXPECT_EQ(server.status().dropped, 1u);
  EXPECT_EQ(server.status().queue_depth, 1u);
  // The dropped peer sees the connection closed.
  char c;
  EXPECT_EQ(::recv(bad, &c, 1, 0), 0);
  ::close(bad);
  for (int i = 0; i < 50; ++i) server.publish_pose(i, pose(i));
  ASSERT_TRUE(server.flush(20s));
  EXPECT_TRUE(good.wait_for([](const Received& r) { return r.transforms.size() == 50; }));
}

TEST(IgtlServer, AClientThatStopsReadingIsDisconnectedAndHoldsNobodyUp) {
  OpenIgtlinkConfig cfg = local_config();
  cfg.send_timeout_ms = 300;
  IgtlServer server(cfg);
  const int stalled = connect_raw_peer(server.port());  // connects, never reads
  ASSERT_GE(stalled, 0);
  IgtlClient good;
  ASSERT_TRUE(good.connect(server.port()));
  ASSERT_TRUE(poll_until([&] { return server.clients() == 2; }));
  // Far more than the socket buffers hold: the stalled client's writes block, then time out.
  for (int k = 0; k < 12; ++k) {
    server.publish_dense_cloud(k, cloud(200000, true));
    for (int i = 0; i < 30; ++i) server.publish_pose(k + i / 30.0, pose(i));
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_TRUE(poll_until([&] { return server.clients_dropped() == 1; })) << "the stalled client is dropped";
  EXPECT_EQ(server.clients(), 1u);
  server.publish_dense_cloud(99.0, cloud(1234, false));
  ASSERT_TRUE(server.flush(30s));
  EXPECT_TRUE(good.wait_for([](const Received& r) {
    const auto it = r.clouds.find("DenseCloud");
    return it != r.clouds.end() && it->second.points == 1234;
  })) << "the good client got the newest cloud";
  // Poses share the good client's connection with the clouds: a burst of 30 poses every 20 ms
  // behind 7 MB clouds overflows its 64 waiting poses (the oldest go), but the newest arrives.
  const Received r = good.copy();
  ASSERT_FALSE(r.transform_stamps.empty());
  EXPECT_NEAR(r.transform_stamps.back(), 11.0 + 29.0 / 30.0, 1e-6) << "the newest pose";
  EXPECT_GE(r.transforms.size(), 64u);
  ::close(stalled);
}

TEST(IgtlServer, ALateClientGetsTheNewestCloudsAndAnEmptyOneAfterAReset) {
  IgtlServer server(local_config());
  server.publish_dense_cloud(1.0, cloud(10, false));
  server.publish_dense_cloud(2.0, cloud(321, false));
  server.publish_sparse_map(2.0, cloud(45, false));
  ASSERT_TRUE(server.flush(20s));
  IgtlClient late;
  ASSERT_TRUE(late.connect(server.port()));
  ASSERT_TRUE(late.wait_for([](const Received& r) { return r.clouds.size() == 2; }));
  const Received r = late.copy();
  EXPECT_EQ(r.clouds.at("DenseCloud").points, 321);
  EXPECT_EQ(r.clouds.at("SparseMap").points, 45);
  // A reset empties the cloud: an empty POLYDATA.
  server.publish_dense_cloud(3.0, std::make_shared<PointCloud>());
  EXPECT_TRUE(late.wait_for([](const Received& now) { return now.clouds.at("DenseCloud").points == 0; }));
}

TEST(IgtlServer, QueriesAreAnsweredWithTheNewestMessageOfTheDevice) {
  IgtlServer server(local_config());
  IgtlClient client;
  ASSERT_TRUE(client.connect(server.port()));
  ASSERT_TRUE(poll_until([&] { return server.clients() == 1; }));
  server.publish_pose(7.0, pose(3));
  server.publish_dense_cloud(7.0, cloud(222, false));
  server.publish_sparse_map(7.0, cloud(33, false));
  server.publish_state(7.5, "LOST", "no map point in view");
  ASSERT_TRUE(server.flush(20s));
  const auto polydata = [](const Received& r) { return r.count.count("POLYDATA") ? r.count.at("POLYDATA") : 0; };
  ASSERT_TRUE(client.wait_for([&](const Received& r) { return r.transforms.size() == 1 && polydata(r) == 2; }));
  ASSERT_TRUE(client.query("GET_TRANS", "Laparoscope"));
  ASSERT_TRUE(client.query("GET_POLYDATA", "DenseCloud"));  // that device only
  ASSERT_TRUE(client.query("GET_STATUS", ""));
  ASSERT_TRUE(client.query("GET_IMAGE", ""));                 // no frame yet: nothing to send
  ASSERT_TRUE(client.query("GET_POLYDATA", "NoSuchDevice"));  // none of ours: nothing either
  ASSERT_TRUE(client.wait_for([&](const Received& r) { return r.transforms.size() == 2 && polydata(r) == 3; }));
  std::this_thread::sleep_for(100ms);  // room for anything wrongly sent
  const Received r = client.copy();
  EXPECT_EQ(r.transforms.size(), 2u);
  EXPECT_NEAR(r.transform_stamps.back(), 7.0, 1e-6);
  EXPECT_EQ(polydata(r), 3);
  EXPECT_EQ(r.clouds.at("DenseCloud").points, 222);
  EXPECT_EQ(r.last_status_code, 4) << "LOST";
  EXPECT_EQ(r.count.count("IMAGE"), 0u);
  EXPECT_EQ(server.clients(), 1u) << "a query is no garbage";
}

TEST(IgtlServer, AClientBeyondMaxClientsIsRefusedAndAPortInUseIsAClearError) {
  OpenIgtlinkConfig cfg = local_config();
  cfg.max_clients = 1;
  IgtlServer server(cfg);
  IgtlClient first, second;
  ASSERT_TRUE(first.connect(server.port()));
  ASSERT_TRUE(poll_until([&] { return server.clients() == 1; }));
  ASSERT_TRUE(second.connect(server.port()));
  EXPECT_TRUE(second.wait_for([](const Received& r) { return r.closed; })) << "refused: closed at once";
  EXPECT_EQ(server.clients(), 1u);

  OpenIgtlinkConfig same = local_config();
  same.port = server.port();
  try {
    IgtlServer other(same);
    ADD_FAILURE() << "a second server on the same port";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(server.port())), std::string::npos) << e.what();
  }
  OpenIgtlinkConfig bad = local_config();
  bad.bind = "localhost";
  EXPECT_THROW(IgtlServer{bad}, ConfigError);
}

// The server pipeline on the synthetic sequence, published to DDS's stand-in (the recorder) and to
// OpenIGTLink at once: the library client gets every pose the pipeline published and the final cloud.
TEST(IgtlServer, ThePipelinesPosesAndFinalCloudReachAClient) {
  ServerConfig cfg = test::small_config();
  cfg.source.max_frames = 60;
  cfg.integrations.openigtlink = local_config();
  IgtlServer igtl(cfg.integrations.openigtlink);
  IgtlClient client;
  ASSERT_TRUE(client.connect(igtl.port()));
  ASSERT_TRUE(poll_until([&] { return igtl.clients() == 1; }));
  test::RecordingSink recorder;
  IgtlSink igtl_sink(igtl);
  FanOutSink sink({&recorder, &igtl_sink});
  OpenedSource opened = open_source(cfg);
  ServerPipeline p(cfg, std::move(opened.source), opened.intrinsics, sink, &PluginRegistry::instance());
  p.start();
  ASSERT_EQ(p.wait(), RunOutcome::kFinished) << p.failure();
  ASSERT_TRUE(p.flush_publishing(30s));
  const test::Recorded rec = recorder.copy();
  ASSERT_FALSE(rec.dense_clouds.empty());
  const std::size_t final_points = rec.dense_clouds.back()->size();
  ASSERT_TRUE(client.wait_for([&](const Received& r) {
    const auto it = r.clouds.find("DenseCloud");
    return r.transforms.size() >= rec.poses.size() && it != r.clouds.end() &&
           it->second.points == static_cast<int>(final_points);
  })) << client.copy().transforms.size()
      << " of " << rec.poses.size() << " poses";
  const Received r = client.copy();
  EXPECT_GE(r.transforms.size() * 100, rec.poses.size() * 99) << "at least 99 % of the poses";
  EXPECT_EQ(r.transforms.size(), rec.poses.size());
  for (std::size_t i = 0; i < rec.poses.size(); i += 13) {
    const Eigen::Matrix4d M = rec.poses[i].T_w_c.matrix();
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 4; ++b) EXPECT_NEAR(r.transforms[i][static_cast<std::size_t>(4 * a + b)], M(a, b), 1e-4);
  }
  EXPECT_GT(r.count.at("IMAGE"), 0);
  EXPECT_GT(r.count.at("STATUS"), 0);
  EXPECT_GT(r.clouds.at("SparseMap").points, 100);
  bool row = false;
  for (const auto& stage : p.status().stages) row = row || stage.name == "openigtlink";
  EXPECT_TRUE(row) << "the endpoint has its row in the status";
  EXPECT_GE(r.clouds.at("KeyframePath").points, 3);
  EXPECT_EQ(r.crc_failures, 0);
}

}  // namespace
}  // namespace qdslam::server
