// qdslam-bench-viewer: the browser view's server measured with a WebSocket client on Boost.Beast
// (viewer_ws_client.hpp), loopback only:
//   latency  --poses poses at --rate Hz: publish_pose() -> the client has the JSON message (its
//            stamp is the send time); p50 / p99 / max.
//   cloud    --clouds clouds of --cloud-points coloured points, one at a time, sent whole
//            (max_cloud_points 0): publish_dense_cloud() -> the client has the whole binary
//            message; and the server's encoding alone.
//   stall    the server pipeline on --sequence (pace fast, sequential mapping: every case does the
//            same work) with the viewer on, --rounds times per case: no browser, a client reading
//            everything, and a client that completes the WebSocket handshake and never reads.
//            Tracking-thread CPU per frame, p50 / p99 per case and the change against `none`.
// What a real browser adds (parsing, the GPU upload) is measured with tests/viewer/browser_check.mjs
// (docs/integrations.md "Measured"). JSON on stdout, progress on stderr. Run it in a private
// network namespace: tests/transport/run_in_netns.sh build/release/server/qdslam-bench-viewer --sequence DIR
#include <CLI/CLI.hpp>
#include <algorithm>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>

#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "core/base/stage_stats.hpp"
#include "core/dense/plugin_registry.hpp"
#include "server/bench/bench_common.hpp"
#include "server/bench/viewer_ws_client.hpp"
#include "server/integrations/viewer/viewer_server.hpp"
#include "server/integrations/viewer_sink.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"

using namespace std::chrono_literals;
using nlohmann::json;
using namespace qdslam;
using namespace qdslam::server;

namespace {

ViewerConfig endpoint() {
  ViewerConfig c;
  c.enabled = true;
  c.port = 0;
  return c;
}

bool wait_for_clients(const ViewerServer& v, std::size_t n) {
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (v.clients() != n) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

json latency(int poses, double rate) {
  ViewerServer server(endpoint(), "live", "bench");
  ViewerWsClient client(server.port());
  if (!wait_for_clients(server, 1)) throw Error("the client could not connect");
  bench::publish_poses(poses, rate, [&](double stamp, const SE3d& T) { server.publish_pose(stamp, T); });
  client.wait(
      [&](const auto& texts, const auto&, bool) {
        return std::count_if(texts.begin(), texts.end(), [](const json& t) { return t["type"] == "pose"; }) >= poses;
      },
      10s);
  const auto texts = client.texts_of("");
  const auto times = client.text_times();
  std::vector<double> ms;
  for (std::size_t i = 0; i < texts.size(); ++i)
    if (texts[i]["type"] == "pose") ms.push_back(1e3 * (times[i] - texts[i]["stamp"].get<double>()));
  json j = bench::summary(ms);
  j["sent"] = poses;
  j["received"] = ms.size();  // latest wins: a pose replaced by a newer one before its write is not sent
  return j;
}

json clouds(int count, std::size_t points) {
  ViewerConfig cfg = endpoint();
  cfg.max_cloud_points = 0;
  ViewerServer server(cfg, "live", "bench");
  ViewerWsClient client(server.port());
  if (!wait_for_clients(server, 1)) throw Error("the client could not connect");
  const auto cloud = bench::grid_cloud(points);
  std::vector<double> ms;
  for (int k = 0; k < count; ++k) {
    const std::size_t before = client.binaries().size();
    const double t0 = steady_seconds();
    server.publish_dense_cloud(k, cloud);
    if (!client.wait([&](const auto&, const auto& bin, bool) { return bin.size() > before; }, 60s))
      throw Error("a cloud did not arrive within 60 s");
    ms.push_back(1e3 * (client.binary_times().back() - t0));
    std::cerr << "cloud " << k + 1 << "/" << count << ": " << ms.back() << " ms\n";
  }
  json j = bench::summary(ms);
  j["points"] = points;
  j["each_ms"] = ms;
  std::vector<double> encode;
  for (int k = 0; k < 3; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    const std::string m = viewer_wire::cloud(viewer_wire::Kind::kDense, 0.0, *cloud, 0);
    encode.push_back(ms_since(t0));
    j["message_bytes"] = m.size();
  }
  j["server_encode"] = bench::summary(encode);
  return j;
}

std::vector<double> pipeline_run(const std::string& sequence, const std::string& who) {
  ServerConfig cfg = bench::stall_run_config(sequence);
  cfg.integrations.viewer = endpoint();
  cfg.integrations.viewer.send_timeout_ms = 600000;  // the stalled client stays connected
  ViewerServer viewer(cfg.integrations.viewer, "live", "bench");
  std::unique_ptr<ViewerWsClient> client;
  if (who != "none") client = std::make_unique<ViewerWsClient>(viewer.port(), /*read=*/who == "normal");
  if (!wait_for_clients(viewer, who == "none" ? 0u : 1u)) throw Error("the client could not connect");
  bench::NullSink dds;
  ViewerSink viewer_sink(viewer);
  FanOutSink sink({&dds, &viewer_sink});
  return bench::tracking_cpu_of_run(cfg, sink);
}

}  // namespace

int main(int argc, char** argv) {
  return bench::endpoint_bench_main(argc, argv, "qdslam-bench-viewer",
                                    "pose latency, 1M-point cloud delivery and tracking with a stalled browser, for "
                                    "the browser view's server (loopback; run inside tests/transport/run_in_netns.sh)",
                                    {latency, clouds, pipeline_run});
}
