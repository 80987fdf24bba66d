// The browser view's server (server/integrations/viewer): its wire format, and the server read by
// a client of our own on Boost.Beast over loopback TCP: the page and three.js are served and
// nothing else, a browser gets hello, the newest status and the thinned cloud, commands
// round-trip with their ids, bad input gets an error reply or a disconnect, a browser that stops
// reading is dropped while another one goes on, and max_clients is kept.
#include "server/integrations/viewer/viewer_server.hpp"

#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <future>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "core/base/error.hpp"
#include "server/bench/viewer_ws_client.hpp"
#include "server/integrations/viewer/viewer_protocol.hpp"

namespace qdslam::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;
using nlohmann::json;

PointCloud grid_cloud(std::size_t n) {
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    c.points.emplace_back(static_cast<float>(i), static_cast<float>(i % 7), 1.0f);
    c.colors.push_back({static_cast<std::uint8_t>(i % 256), 10, 20});
  }
  return c;
}

ViewerConfig test_config() {
  ViewerConfig c;
  c.enabled = true;
  c.port = 0;
  c.send_timeout_ms = 500;
  c.max_clients = 3;
  return c;
}

// --- wire format ---------------------------------------------------------------------------------

TEST(ViewerWire, CloudIsThinnedToTheBudgetWithItsColours) {
  const PointCloud c = grid_cloud(1000);
  const std::string m = viewer_wire::cloud(viewer_wire::Kind::kDense, 2.5, c, 100);
  const auto h = viewer_wire::read_header(m);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->kind, viewer_wire::Kind::kDense);
  EXPECT_EQ(h->count, 100u);
  EXPECT_EQ(h->a, 1000u) << "the size before thinning";
  EXPECT_DOUBLE_EQ(h->stamp, 2.5);
  ASSERT_EQ(m.size(), viewer_wire::kHeaderBytes + 100u * 15u);
  // Point k of the message is point 10 k of the cloud (stride 10), colour after all positions.
  float xyz[3];
  std::memcpy(xyz, m.data() + viewer_wire::kHeaderBytes + 12 * 37, 12);
  EXPECT_EQ(xyz[0], 370.0f);
  EXPECT_EQ(xyz[1], static_cast<float>(370 % 7));
  EXPECT_EQ(static_cast<unsigned char>(m[viewer_wire::kHeaderBytes + 100 * 12 + 3 * 37]), 370 % 256);
  // No budget: every point.
  EXPECT_EQ(viewer_wire::read_header(viewer_wire::cloud(viewer_wire::Kind::kSparse, 0, c, 0))->count, 1000u);
}

TEST(ViewerWire, CloudWithoutColoursIsGrey) {
  PointCloud c;
  c.points.assign(3, Eigen::Vector3f(1, 2, 3));
  const std::string m = viewer_wire::cloud(viewer_wire::Kind::kSparse, 0, c, 0);
  EXPECT_EQ(static_cast<unsigned char>(m.back()), 200);
}

TEST(ViewerWire, FrameCarriesFeaturesThenTheJpeg) {
  const std::vector<unsigned char> jpeg{0xff, 0xd8, 0x01, 0xff, 0xd9};
  const std::string m = viewer_wire::frame(1.0, 320, 240, {{10.5f, 20.25f}, {30, 40}}, jpeg);
  const auto h = viewer_wire::read_header(m);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->kind, viewer_wire::Kind::kFrame);
  EXPECT_EQ(h->count, 2u);
  EXPECT_EQ(h->a, 320u);
  EXPECT_EQ(h->b, 240u);
  float uv[2];
  std::memcpy(uv, m.data() + viewer_wire::kHeaderBytes, 8);
  EXPECT_EQ(uv[0], 10.5f);
  EXPECT_EQ(uv[1], 20.25f);
  EXPECT_EQ(m.substr(viewer_wire::kHeaderBytes + 16), std::string(jpeg.begin(), jpeg.end()));
}

TEST(ViewerWire, StatusPoseAndPathAreJson) {
  transport::Status s;
  s.tracking_state = "OK";
  s.keyframes = 7;
  s.stages.push_back({"tracking", 5.0, 9.0, 1, 2, 100, 3});
  const json js = json::parse(viewer_wire::status(s));
  EXPECT_EQ(js["type"], "status");
  EXPECT_EQ(js["tracking_state"], "OK");
  EXPECT_EQ(js["keyframes"], 7);
  EXPECT_EQ(js["stages"][0]["name"], "tracking");
  EXPECT_EQ(js["stages"][0]["dropped"], 3);
  SE3d T = SE3d::Identity();
  T.translation() = Eigen::Vector3d(1, 2, 3);
  const json jp = json::parse(viewer_wire::pose(4.0, T));
  ASSERT_EQ(jp["T"].size(), 16u);
  EXPECT_EQ(jp["T"][3], 1.0) << "row-major: T[0][3] is tx";
  EXPECT_EQ(jp["T"][7], 2.0);
  EXPECT_EQ(jp["T"][15], 1.0);
  const json jt = json::parse(viewer_wire::path(4.0, {{1.0, T}, {2.0, SE3d::Identity()}}));
  ASSERT_EQ(jt["poses"].size(), 2u);
  EXPECT_EQ(jt["poses"][0][2], 3.0);
  EXPECT_EQ(jt["poses"][1][6], 1.0) << "qw of the identity";
}

TEST(ViewerWire, CommandsAreParsedAndBadOnesSayWhy) {
  auto p = viewer_wire::parse_command(R"({"type":"command","id":5,"command":"save_map","argument":"m.qdmap"})");
  EXPECT_TRUE(p.error.empty()) << p.error;
  EXPECT_EQ(p.id, 5u);
  EXPECT_EQ(p.command.command, "save_map");
  EXPECT_EQ(p.command.argument, "m.qdmap");
  EXPECT_EQ(p.command.request_id, 5u);
  EXPECT_NE(viewer_wire::parse_command("not json").error.find("JSON"), std::string::npos);
  EXPECT_NE(viewer_wire::parse_command(R"({"type":"hello"})").error.find("type"), std::string::npos);
  EXPECT_NE(viewer_wire::parse_command(R"({"type":"command","id":1})").error.find("command"), std::string::npos);
  EXPECT_NE(viewer_wire::parse_command(R"({"type":"command","command":"x","argument":3})").error.find("argument"),
            std::string::npos);
  EXPECT_FALSE(viewer_wire::read_header("short"));
}

// --- the server ----------------------------------------------------------------------------------

struct HttpResult {
  int status = 0;
  std::string content_type, body;
};

HttpResult http_get(int port, const std::string& target, http::verb verb = http::verb::get) {
  net::io_context io;
  beast::tcp_stream s(io);
  s.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
  http::request<http::string_body> req{verb, target, 11};
  req.set(http::field::host, "127.0.0.1");
  http::write(s, req);
  beast::flat_buffer b;
  http::response_parser<http::string_body> parser;
  parser.skip(verb == http::verb::head);  // a HEAD response has a length but no body
  http::read(s, b, parser);
  const auto& res = parser.get();
  return {static_cast<int>(res.result_int()), std::string(res[http::field::content_type]), res.body()};
}

// Polls `done` until it holds; false after 10 s.
template <class Pred>
bool eventually(Pred done) {
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (!done()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

const auto has_type = [](const std::string& type) {
  return [type](const std::vector<json>& t, const std::vector<std::string>&, bool) {
    for (const auto& j : t)
      if (j.value("type", "") == type) return true;
    return false;
  };
};

TEST(ViewerServer, ServesThePageAndThreeJsAndNothingElse) {
  ViewerServer v(test_config(), "live", "test");
  ASSERT_GT(v.port(), 0);
  EXPECT_EQ(v.url(), "http://127.0.0.1:" + std::to_string(v.port()) + "/");
  const auto page = http_get(v.port(), "/");
  EXPECT_EQ(page.status, 200);
  EXPECT_NE(page.content_type.find("text/html"), std::string::npos);
  EXPECT_NE(page.body.find("viewer.js"), std::string::npos);
  const auto js = http_get(v.port(), "/viewer.js?v=1");
  EXPECT_EQ(js.status, 200);
  EXPECT_NE(js.content_type.find("javascript"), std::string::npos);
  const auto three = http_get(v.port(), "/three/build/three.module.js");
  EXPECT_EQ(three.status, 200) << "libjs-three is installed by scripts/install-deps";
  EXPECT_NE(three.body.find("WebGLRenderer"), std::string::npos);
  EXPECT_EQ(http_get(v.port(), "/three/examples/jsm/controls/OrbitControls.js").status, 200);
  EXPECT_EQ(http_get(v.port(), "/../../etc/passwd").status, 404);
  EXPECT_EQ(http_get(v.port(), "/three/../../../etc/passwd").status, 404);
  EXPECT_EQ(http_get(v.port(), "/", http::verb::post).status, 405);
  const auto head = http_get(v.port(), "/viewer.css", http::verb::head);
  EXPECT_EQ(head.status, 200);
  EXPECT_TRUE(head.body.empty());
  EXPECT_EQ(http_get(v.port(), "/api/status").body, "{}") << "no status yet";
}

TEST(ViewerServer, BrowserGetsHelloTheNewestStateAndTheThinnedCloud) {
  ViewerConfig cfg = test_config();
  cfg.max_cloud_points = 100;
  ViewerServer v(cfg, "live", "title here");
  transport::Status s;
  s.tracking_state = "INITIALIZING";
  v.publish_status(s);
  s.tracking_state = "OK";
  v.publish_status(s);
  v.publish_dense_cloud(3.0, std::make_shared<const PointCloud>(grid_cloud(1000)));
  ASSERT_TRUE(v.flush(5s));
  // Published before the browser came: it gets the newest of each, after hello.
  ViewerWsClient b(v.port());
  ASSERT_TRUE(b.wait([](const auto& t, const auto& bin, bool) { return t.size() >= 2 && bin.size() >= 1; }));
  const auto hello = b.texts_of("hello");
  ASSERT_EQ(hello.size(), 1u);
  EXPECT_EQ(hello[0]["mode"], "live");
  EXPECT_EQ(hello[0]["title"], "title here");
  EXPECT_TRUE(hello[0]["commands"].empty()) << "no handler: no buttons";
  const auto st = b.texts_of("status");
  ASSERT_EQ(st.size(), 1u) << "latest wins";
  EXPECT_EQ(st[0]["tracking_state"], "OK");
  const auto h = viewer_wire::read_header(b.binaries().at(0));
  ASSERT_TRUE(h);
  EXPECT_EQ(h->count, 100u);
  EXPECT_EQ(h->a, 1000u);
  EXPECT_EQ(v.clients(), 1u);
  // Live: a pose and the path arrive as they are published; /api/status has the newest status.
  SE3d T = SE3d::Identity();
  T.translation().x() = 0.25;
  v.publish_pose(4.0, T);
  v.publish_path(4.0, {{1.0, SE3d::Identity()}, {4.0, T}});
  ASSERT_TRUE(b.wait(has_type("pose")));
  ASSERT_TRUE(b.wait(has_type("path")));
  EXPECT_EQ(b.texts_of("pose")[0]["T"][3], 0.25);
  EXPECT_EQ(b.texts_of("path")[0]["poses"].size(), 2u);
  EXPECT_EQ(json::parse(http_get(v.port(), "/api/status").body)["tracking_state"], "OK");
  // The viewer's own row in the status it sends.
  bool row = false;
  v.publish_status(s);
  ASSERT_TRUE(b.wait([](const auto& t, const auto&, bool) {
    int n = 0;
    for (const auto& j : t) n += j.value("type", "") == "status";
    return n >= 2;
  }));
  const json last = b.texts_of("status").back();
  for (const auto& r : last["stages"]) row = row || r["name"] == "viewer";
  EXPECT_TRUE(row) << last.dump();
  // The server's status has the row already (ViewerSink::add_stages): not a second one.
  s.stages.push_back(v.status());
  v.publish_status(s);
  ASSERT_TRUE(b.wait([](const auto& t, const auto&, bool) {
    int n = 0;
    for (const auto& j : t) n += j.value("type", "") == "status";
    return n >= 3;
  }));
  int rows = 0;
  const json again = b.texts_of("status").back();
  for (const auto& r : again["stages"]) rows += r["name"] == "viewer";
  EXPECT_EQ(rows, 1);
}

TEST(ViewerServer, FramesCarryTheTrackedFeaturesAndAreRateLimited) {
  ViewerConfig cfg = test_config();
  cfg.image_scale = 0.5;
  cfg.image_rate_hz = 1;
  ViewerServer v(cfg, "live", "t");
  cv::Mat image(240, 320, CV_8UC3, cv::Scalar(30, 60, 90));
  v.publish_frame(1.0, image, {{100, 50}});  // no browser: not encoded
  ViewerWsClient b(v.port());
  ASSERT_TRUE(b.wait(has_type("hello")));
  for (int i = 0; i < 5; ++i) v.publish_frame(2.0 + i, image, {{100, 50}, {10, 20}});
  ASSERT_TRUE(v.flush(5s));
  ASSERT_TRUE(b.wait([](const auto&, const auto& bin, bool) { return !bin.empty(); }));
  std::this_thread::sleep_for(200ms);
  const auto bins = b.binaries();
  ASSERT_EQ(bins.size(), 1u) << "one frame a second (image_rate_hz 1)";
  const auto h = viewer_wire::read_header(bins[0]);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->kind, viewer_wire::Kind::kFrame);
  EXPECT_EQ(h->a, 160u);
  EXPECT_EQ(h->b, 120u);
  ASSERT_EQ(h->count, 2u);
  float uv[2];
  std::memcpy(uv, bins[0].data() + viewer_wire::kHeaderBytes, 8);
  EXPECT_FLOAT_EQ(uv[0], 50.0f) << "features scaled with the image";
  EXPECT_FLOAT_EQ(uv[1], 25.0f);
  const std::string jpeg = bins[0].substr(viewer_wire::kHeaderBytes + 16);
  const cv::Mat decoded = cv::imdecode(std::vector<unsigned char>(jpeg.begin(), jpeg.end()), cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.cols, 160);
  EXPECT_EQ(decoded.rows, 120);
}

TEST(ViewerServer, CommandsRoundTripAndBadMessagesGetErrorReplies) {
  ViewerServer v(test_config(), "live", "t");
  std::mutex m;
  std::vector<transport::Command> seen;
  v.set_commands({{"save_map", "path", "write the map"}, {"reset", "", "start over"}},
                 [&](const transport::Command& c) {
                   {
                     std::lock_guard lock(m);
                     seen.push_back(c);
                   }
                   transport::CommandReply r;
                   r.ok = c.command == "save_map";
                   r.message = r.ok ? "saved " + c.argument : "unknown command '" + c.command + "'";
                   if (c.command == "boom") throw std::runtime_error("the handler failed");
                   return r;
                 });
  ViewerWsClient b(v.port());
  ASSERT_TRUE(b.wait(has_type("hello")));
  EXPECT_EQ(b.texts_of("hello")[0]["commands"].size(), 2u);
  EXPECT_EQ(b.texts_of("hello")[0]["commands"][0]["argument"], "path");
  b.send(R"({"type":"command","id":7,"command":"save_map","argument":"a.qdmap"})");
  b.send("{not json");
  b.send(R"({"type":"command","id":9,"command":"boom"})");
  b.send(R"({"type":"command","id":8,"command":"nope"})");
  ASSERT_TRUE(b.wait([](const auto& t, const auto&, bool) {
    int n = 0;
    for (const auto& j : t) n += j.value("type", "") == "reply";
    return n >= 4;
  }));
  std::map<std::uint64_t, json> replies;
  for (const auto& r : b.texts_of("reply")) replies[r["id"].get<std::uint64_t>()] = r;
  EXPECT_EQ(replies[7]["ok"], true);
  EXPECT_EQ(replies[7]["message"], "saved a.qdmap");
  EXPECT_EQ(replies[0]["ok"], false);
  EXPECT_NE(replies[0]["message"].get<std::string>().find("not a command"), std::string::npos);
  EXPECT_EQ(replies[9]["ok"], false);
  EXPECT_EQ(replies[9]["message"], "the handler failed");
  EXPECT_EQ(replies[8]["ok"], false);
  std::lock_guard lock(m);
  ASSERT_EQ(seen.size(), 3u) << "the malformed message never reaches the handler";
  EXPECT_EQ(seen[0].request_id, 7u);
  EXPECT_EQ(seen[0].client_id.rfind("viewer-", 0), 0u);
  EXPECT_EQ(v.clients(), 1u) << "error replies keep the connection";
}

TEST(ViewerServer, BinaryOrOversizedInputDisconnectsThatBrowserOnly) {
  ViewerServer v(test_config(), "live", "t");
  ViewerWsClient good(v.port());
  ViewerWsClient bad(v.port());
  ViewerWsClient big(v.port());
  ASSERT_TRUE(bad.wait(has_type("hello")));
  ASSERT_TRUE(big.wait(has_type("hello")));
  bad.send("\x01\x02garbage", true);
  EXPECT_TRUE(bad.wait([](const auto&, const auto&, bool closed) { return closed; }));
  big.send(std::string(200 * 1024, 'x'));
  EXPECT_TRUE(big.wait([](const auto&, const auto&, bool closed) { return closed; }));
  v.publish_pose(1.0, SE3d::Identity());
  EXPECT_TRUE(good.wait(has_type("pose"))) << "the other browser goes on";
  // A browser may see its connection close before the server's I/O thread has counted it (Beast
  // answers an oversized message with a close frame of its own first).
  EXPECT_TRUE(eventually([&] { return v.clients_dropped() == 2u && v.clients() == 1u; }))
      << v.clients_dropped() << " dropped, " << v.clients() << " connected";
}

TEST(ViewerServer, BrowserThatStopsReadingIsDroppedAndTheOtherGoesOn) {
  ViewerConfig cfg = test_config();
  cfg.max_cloud_points = 0;
  cfg.send_timeout_ms = 2000;
  ViewerServer v(cfg, "live", "t");
  ViewerWsClient good(v.port());
  ViewerWsClient stalled(v.port(), /*read=*/false);
  ASSERT_TRUE(good.wait(has_type("hello")));
  ASSERT_TRUE(eventually([&] { return v.clients() == 2u; }));
  // 2M points = 30 MB a message: far more than the socket buffers of a browser that never reads.
  auto cloud = std::make_shared<const PointCloud>(grid_cloud(2000000));
  for (int i = 0; i < 3; ++i) {
    v.publish_dense_cloud(i, cloud);
    v.publish_pose(i, SE3d::Identity());
  }
  // Publishing only posts: it returned long before the stalled browser's send timeout.
  EXPECT_EQ(v.clients(), 2u) << "publishing waited for the stalled browser";
  ASSERT_TRUE(good.wait([](const auto&, const auto& bin,
                           bool) { return !bin.empty() && viewer_wire::read_header(bin.back())->stamp == 2.0; },
                        30s))
      << "the reading browser gets the newest cloud";
  EXPECT_TRUE(eventually([&] { return v.clients_dropped() == 1u; }))
      << "the stalled browser is dropped after send_timeout_ms";
  EXPECT_TRUE(v.flush(10s));
}

TEST(ViewerServer, MaxClientsIsKept) {
  ViewerConfig cfg = test_config();
  cfg.max_clients = 1;
  ViewerServer v(cfg, "live", "t");
  ViewerWsClient first(v.port());
  ASSERT_TRUE(first.wait(has_type("hello")));
  EXPECT_THROW(ViewerWsClient second(v.port()), beast::system_error) << "HTTP 503 instead of the upgrade";
  EXPECT_EQ(v.clients(), 1u);
}

TEST(ViewerServer, BadSettingsAreClearErrors) {
  ViewerConfig cfg = test_config();
  cfg.bind = "not-an-address";
  EXPECT_THROW(cfg.check(), ConfigError);
  try {
    ViewerServer v(cfg, "live", "t");
    FAIL() << "accepted a bad address";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("not-an-address"), std::string::npos);
  }
  cfg = test_config();
  ViewerServer first(cfg, "live", "t");
  cfg.port = first.port();
  try {
    ViewerServer second(cfg, "live", "t");
    FAIL() << "two servers on one port";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(std::to_string(cfg.port)), std::string::npos);
  }
  cfg = test_config();
  cfg.web_root = "/nonexistent/page";
  EXPECT_THROW(ViewerServer(cfg, "live", "t"), IoError);
}

}  // namespace
}  // namespace qdslam::server
