// qdslam-nav-example: how navigation software uses qdslam::client::NavClient.
//
// 1. Create a NavClient with the same DDS settings as the server (domain, namespace, profile).
// 2. Wait until the server is discovered.
// 3. Read the latest camera pose whenever you need it; its age tells you whether it is fresh
//    enough to draw an overlay (here: warn when older than --max-age-ms).
// 4. When the exploration sweep is over, ask the server to finish it (--finish) and wait for
//    the dense reconstruction, then use it (here: print its size and bounding box).
//
//   qdslam-nav-example --loopback --finish --seconds 20
//
// Exit 0 when it ran as asked, 1 on errors, 2 when the server or the cloud did not show up in time.
#include <cstdio>
#include <iostream>

#include "clients/dds_cli.hpp"
#include "clients/nav_client.hpp"
#include "core/base/error.hpp"

using namespace qdslam;
using namespace std::chrono_literals;

int main(int argc, char** argv) {
  CLI::App app{"qdslam-nav-example: follow the camera pose and fetch the dense cloud (NavClient example)"};
  client::DdsCli dds;
  dds.add_to(app);
  double seconds = 10, max_age_ms = 100;
  bool finish = false;
  app.add_option("--seconds", seconds, "how long to follow the pose")->check(CLI::PositiveNumber);
  app.add_option("--max-age-ms", max_age_ms, "a pose older than this is reported as stale")->check(CLI::PositiveNumber);
  app.add_flag("--finish", finish, "send finish_exploration at the end and wait for the dense cloud");
  CLI11_PARSE(app, argc, argv);

  try {
    client::NavClient nav(dds.options, "nav-example");
    if (!nav.wait_for_server(10s)) {
      std::cerr << "nav-example: no qdslam server on domain " << dds.options.domain_id << "\n";
      return 2;
    }
    std::cerr << "nav-example: server found, following the camera for " << seconds << " s\n";

    // Follow the pose: block on each new pose (no polling); a real application would instead
    // call latest_pose() from its render loop.
    const auto end = client::deadline_after(seconds);
    std::uint64_t last = 0;
    while (std::chrono::steady_clock::now() < end) {
      const auto p = nav.wait_for_pose(last, 500ms);
      if (!p) {
        std::cerr << "nav-example: no pose for 500 ms (tracking lost or server paused)\n";
        continue;
      }
      last = p->sequence;
      const auto age_ms = std::chrono::duration<double, std::milli>(p->age).count();
      const Eigen::Vector3d c = p->pose.T_w_c.translation();  // camera centre in the map frame
      std::printf("pose #%llu t=%.3f camera at [%.2f %.2f %.2f] age %.2f ms%s\n",
                  static_cast<unsigned long long>(p->sequence), p->pose.timestamp, c.x(), c.y(), c.z(), age_ms,
                  age_ms > max_age_ms ? " STALE" : "");
    }
    if (const auto s = nav.latest_status())
      std::printf("status: tracking %s, %u keyframes, %llu dense points\n", s->tracking_state.c_str(), s->keyframes,
                  static_cast<unsigned long long>(s->dense_points));

    if (!finish) return 0;
    const auto before = nav.latest_dense_cloud();
    const auto r = nav.command("finish_exploration");
    if (!r.ok()) {
      std::cerr << "nav-example: finish_exploration: "
                << (r.outcome == client::CommandOutcome::kTimeout ? "no reply" : r.reply.message) << "\n";
      return r.outcome == client::CommandOutcome::kTimeout ? 2 : 1;
    }
    // The dense cloud is published (transient-local) once densification has caught up; wait for
    // one newer than what we had.
    const auto cloud = nav.wait_for_dense_cloud(before ? before->generation : 0, 120s);
    if (!cloud) {
      std::cerr << "nav-example: no dense cloud within 120 s\n";
      return 2;
    }
    Eigen::Vector3f lo = Eigen::Vector3f::Zero(), hi = Eigen::Vector3f::Zero();
    if (!cloud->cloud.empty()) {
      lo = hi = cloud->cloud.points.front();
      for (const auto& pt : cloud->cloud.points) {
        lo = lo.cwiseMin(pt);
        hi = hi.cwiseMax(pt);
      }
    }
    std::printf("dense cloud: %zu points, bbox [%.1f %.1f %.1f]..[%.1f %.1f %.1f]\n", cloud->cloud.size(), lo.x(),
                lo.y(), lo.z(), hi.x(), hi.y(), hi.z());
    return 0;
  } catch (const Error& e) {
    std::cerr << "nav-example: " << e.what() << "\n";
    return 1;
  }
}
