// qdslam-bench-igtl: the OpenIGTLink endpoint measured with a client on the OpenIGTLink library
// (igtl_library_client.hpp), loopback only:
//   latency  --poses poses at --rate Hz: publish_pose() -> the client has unpacked the TRANSFORM
//            (CRC checked); p50 / p99 / max.
//   cloud    --clouds clouds of --cloud-points coloured points, one at a time: publish_dense_cloud()
//            -> the client has unpacked the POLYDATA (packing, CRC, TCP, the library's decoding);
//            and the server's packing alone.
//   stall    the server pipeline on --sequence (pace fast, sequential mapping: every case does the
//            same work) with the endpoint on, --rounds times per case: no client, a library client
//            reading everything, and a client that connects and never reads. Tracking-thread CPU per
//            frame, p50 / p99 per case and the change against `none`.
// JSON on stdout, progress on stderr. Run it in a private network namespace:
//   tests/transport/run_in_netns.sh build/release/server/qdslam-bench-igtl --sequence DIR
#include <unistd.h>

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
#include "server/bench/igtl_library_client.hpp"
#include "server/integrations/igtl_server.hpp"
#include "server/integrations/igtl_sink.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"

using namespace std::chrono_literals;
using nlohmann::json;
using namespace qdslam;
using namespace qdslam::server;

namespace {

OpenIgtlinkConfig endpoint() {
  OpenIgtlinkConfig c;
  c.enabled = true;
  c.port = 0;
  return c;
}

json latency(int poses, double rate) {
  IgtlServer server(endpoint());
  IgtlLibraryClient client;
  if (!client.connect(server.port()) || !poll_until([&] { return server.clients() == 1; }, 10s))
    throw Error("the client could not connect");
  bench::publish_poses(poses, rate, [&](double stamp, const SE3d& T) { server.publish_pose(stamp, T); });
  client.wait_for([&](const Received& r) { return static_cast<int>(r.transforms.size()) >= poses; }, 10s);
  const Received r = client.copy();
  std::vector<double> ms;
  for (std::size_t i = 0; i < r.transforms.size(); ++i)
    ms.push_back(1e3 * (r.transform_received[i] - r.transform_stamps[i]));
  json j = bench::summary(ms);
  j["sent"] = poses;
  j["received"] = r.transforms.size();
  return j;
}

json clouds(int count, std::size_t points) {
  IgtlServer server(endpoint());
  IgtlLibraryClient client;
  if (!client.connect(server.port()) || !poll_until([&] { return server.clients() == 1; }, 10s))
    throw Error("the client could not connect");
  const auto cloud = bench::grid_cloud(points);
  std::vector<double> ms;
  for (int k = 0; k < count; ++k) {
    const int before = client.copy().count["POLYDATA"];
    const double t0 = steady_seconds();
    server.publish_dense_cloud(k, cloud);
    if (!client.wait_for(
            [&](const Received& r) { return r.count.count("POLYDATA") && r.count.at("POLYDATA") > before; }, 60s))
      throw Error("a cloud did not arrive within 60 s");
    ms.push_back(1e3 * (client.copy().cloud_received - t0));
    std::cerr << "cloud " << k + 1 << "/" << count << ": " << ms.back() << " ms\n";
  }
  json j = bench::summary(ms);
  j["points"] = points;
  j["each_ms"] = ms;
  // The server's own share: packing (thinning, byte order, CRC-64) of the same cloud.
  std::vector<double> pack;
  for (int k = 0; k < 3; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    const igtl_wire::Bytes b = igtl_wire::pack_points("DenseCloud", 0.0, *cloud);
    pack.push_back(ms_since(t0));
    j["message_bytes"] = b->size();
  }
  j["server_pack"] = bench::summary(pack);
  return j;
}

std::vector<double> pipeline_run(const std::string& sequence, const std::string& who) {
  ServerConfig cfg = bench::stall_run_config(sequence);
  cfg.integrations.openigtlink = endpoint();
  cfg.integrations.openigtlink.send_timeout_ms = 600000;  // the stalled client stays connected
  IgtlServer igtl(cfg.integrations.openigtlink);
  std::unique_ptr<IgtlLibraryClient> reader;
  int stalled = -1;
  if (who == "normal") {
    reader = std::make_unique<IgtlLibraryClient>();
    reader->connect(igtl.port());
  } else if (who == "stalled") {
    stalled = connect_raw_peer(igtl.port());
    if (stalled < 0) throw Error("the stalled client could not connect");
  }
  poll_until([&] { return igtl.clients() == (who == "none" ? 0u : 1u); }, 10s);
  bench::NullSink dds;
  IgtlSink igtl_sink(igtl);
  FanOutSink sink({&dds, &igtl_sink});
  const std::vector<double> cpu = bench::tracking_cpu_of_run(cfg, sink);
  if (stalled >= 0) ::close(stalled);
  return cpu;
}

}  // namespace

int main(int argc, char** argv) {
  return bench::endpoint_bench_main(argc, argv, "qdslam-bench-igtl",
                                    "pose latency, 1M-point cloud delivery and tracking with a stalled client, for the "
                                    "OpenIGTLink endpoint (loopback; run inside tests/transport/run_in_netns.sh)",
                                    {latency, clouds, pipeline_run});
}
