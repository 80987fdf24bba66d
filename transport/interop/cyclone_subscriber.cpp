// qdslam-cyclone-sub: a CycloneDDS (C API) subscriber of qdslam's camera_pose and dense_cloud,
// built by idlc from the same IDL files as the Fast DDS side. It proves the ROS 2 wire types
// interoperate across DDS vendors (the interop test) and measures cloud delivery to a second
// vendor over UDP (qdslam-bench-dds).
//
// Output on stdout, one line per event (receive times are CLOCK_MONOTONIC nanoseconds, which
// every process on the host shares):
//   ready
//   pose <stamp_sec> <stamp_nanosec> <x> <y> <z> <qw> <recv_ns>
//   cloud <stamp_sec> <stamp_nanosec> <height> <width> <point_step> <row_step> <is_dense>
//         <fields name:offset:datatype:count,...> <fnv1a64 of data, hex> <recv_ns>
// Exit 0 once --poses and --clouds samples arrived (after --linger), 1 at --timeout or on an error.
#include <CLI/CLI.hpp>
#include <dds/dds.h>
#include <time.h>

#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "geometry_msgs/msg/PoseStamped.h"
#include "sensor_msgs/msg/PointCloud2.h"

namespace {

std::int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

std::uint64_t fnv1a64(const std::uint8_t* data, std::size_t n) {
  std::uint64_t h = 1469598103934665603ull;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= data[i];
    h *= 1099511628211ull;
  }
  return h;
}

// Loopback-only: the lo interface, no multicast, unicast discovery to 127.0.0.1 (what
// dependencies.md measured to keep every packet on the host), 4 MB receive buffer for clouds.
std::string loopback_config() {
  return "<CycloneDDS><Domain id=\"any\">"
         "<General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
         "<AllowMulticast>false</AllowMulticast></General>"
         "<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>"
         "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery>"
         "<Internal><SocketReceiveBufferSize min=\"4MB\"/></Internal>"
         "</Domain></CycloneDDS>";
}

struct Fail {
  std::string what;
};

dds_entity_t check(dds_entity_t e, const char* what) {
  if (e < 0) throw Fail{std::string(what) + ": " + dds_strretcode(e)};
  return e;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"CycloneDDS subscriber of qdslam camera_pose and dense_cloud (interop test / benchmark)"};
  int domain = 0, poses = 1, clouds = 1;
  double timeout_s = 30;
  std::string ns = "qdslam";
  bool loopback = false;
  double linger_s = 0.5;
  app.add_option("--domain", domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--namespace", ns, "topic namespace (rt/<ns>/camera_pose, rt/<ns>/dense_cloud)");
  app.add_option("--poses", poses, "poses to receive before exiting")->check(CLI::NonNegativeNumber);
  app.add_option("--clouds", clouds, "clouds to receive before exiting")->check(CLI::NonNegativeNumber);
  app.add_option("--timeout", timeout_s, "seconds before giving up (exit 1)")->check(CLI::PositiveNumber);
  app.add_flag("--loopback", loopback, "set CYCLONEDDS_URI to the loopback-only configuration");
  app.add_option("--linger", linger_s, "seconds to stay after the last sample, so its acknowledgement goes out")
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  if (loopback) setenv("CYCLONEDDS_URI", loopback_config().c_str(), 1);
  const std::string prefix = ns.empty() ? "rt/" : "rt/" + ns + "/";
  dds_entity_t participant = 0;
  sensor_msgs_msg_dds__PointCloud2_* cloud_sample = nullptr;
  auto cleanup = [&] {
    if (participant > 0) dds_delete(participant);
    if (cloud_sample) sensor_msgs_msg_dds__PointCloud2__free(cloud_sample, DDS_FREE_ALL);
  };
  try {
    participant = check(dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr), "participant");
    const dds_entity_t pose_topic = check(
        dds_create_topic(participant, &geometry_msgs_msg_dds__PoseStamped__desc, (prefix + "camera_pose").c_str(), nullptr, nullptr),
        "camera_pose topic");
    const dds_entity_t cloud_topic = check(
        dds_create_topic(participant, &sensor_msgs_msg_dds__PointCloud2__desc, (prefix + "dense_cloud").c_str(), nullptr, nullptr),
        "dense_cloud topic");

    // The same QoS as qdslam's own readers: reliable; poses volatile keep-last 10; clouds
    // transient-local keep-last 1.
    dds_qos_t* qos = dds_create_qos();
    dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
    dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 10);
    const dds_entity_t pose_reader = check(dds_create_reader(participant, pose_topic, qos, nullptr), "pose reader");
    dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 1);
    dds_qset_durability(qos, DDS_DURABILITY_TRANSIENT_LOCAL);
    const dds_entity_t cloud_reader = check(dds_create_reader(participant, cloud_topic, qos, nullptr), "cloud reader");
    dds_delete_qos(qos);

    const dds_entity_t waitset = check(dds_create_waitset(participant), "waitset");
    check(dds_set_status_mask(pose_reader, DDS_SUBSCRIPTION_MATCHED_STATUS | DDS_DATA_AVAILABLE_STATUS), "status mask");
    check(dds_set_status_mask(cloud_reader, DDS_SUBSCRIPTION_MATCHED_STATUS | DDS_DATA_AVAILABLE_STATUS), "status mask");
    check(dds_waitset_attach(waitset, pose_reader, pose_reader), "attach");
    check(dds_waitset_attach(waitset, cloud_reader, cloud_reader), "attach");

    cloud_sample = sensor_msgs_msg_dds__PointCloud2___alloc();
    const dds_time_t deadline = dds_time() + static_cast<dds_duration_t>(timeout_s * 1e9);
    int got_poses = 0, got_clouds = 0;
    bool ready = false;
    while (got_poses < poses || got_clouds < clouds || !ready) {
      dds_attach_t triggered[2];
      const dds_return_t n = dds_waitset_wait_until(waitset, triggered, 2, deadline);
      if (n < 0) throw Fail{std::string("waitset: ") + dds_strretcode(n)};
      if (n == 0) {
        std::fprintf(stderr, "qdslam-cyclone-sub: timeout after %.1f s (poses %d/%d, clouds %d/%d, matched %s)\n",
                     timeout_s, got_poses, poses, got_clouds, clouds, ready ? "yes" : "no");
        cleanup();
        return 1;
      }
      if (!ready) {
        dds_subscription_matched_status_t a{}, b{};
        dds_get_subscription_matched_status(pose_reader, &a);
        dds_get_subscription_matched_status(cloud_reader, &b);
        if (a.current_count > 0 && b.current_count > 0) {
          ready = true;
          std::printf("ready\n");
          std::fflush(stdout);
        }
      } else {
        // Clear the matched status so it does not keep the waitset triggered.
        dds_subscription_matched_status_t s{};
        dds_get_subscription_matched_status(pose_reader, &s);
        dds_get_subscription_matched_status(cloud_reader, &s);
      }
      void* samples[1] = {nullptr};
      dds_sample_info_t info[1];
      while (dds_take(pose_reader, samples, info, 1, 1) > 0) {
        const std::int64_t now = monotonic_ns();
        if (info[0].valid_data) {
          const auto* p = static_cast<const geometry_msgs_msg_dds__PoseStamped_*>(samples[0]);
          std::printf("pose %d %u %.17g %.17g %.17g %.17g %" PRId64 "\n", p->header.stamp.sec, p->header.stamp.nanosec,
                      p->pose.position.x, p->pose.position.y, p->pose.position.z, p->pose.orientation.w, now);
          ++got_poses;
        }
        dds_return_loan(pose_reader, samples, 1);
      }
      // Clouds are taken into our own sample, not a loan: Cyclone then refills the same data
      // buffer (16-32 MB) every time instead of allocating fresh memory per sample.
      void* cloud_ptr[1] = {cloud_sample};
      while (dds_take(cloud_reader, cloud_ptr, info, 1, 1) > 0) {
        const std::int64_t now = monotonic_ns();
        if (info[0].valid_data) {
          const auto* c = static_cast<const sensor_msgs_msg_dds__PointCloud2_*>(cloud_ptr[0]);
          std::string fields;
          for (std::uint32_t i = 0; i < c->fields._length; ++i) {
            const auto& f = c->fields._buffer[i];
            fields += (i ? "," : "") + std::string(f.name) + ":" + std::to_string(f.offset) + ":" +
                      std::to_string(f.datatype) + ":" + std::to_string(f.count);
          }
          std::printf("cloud %d %u %u %u %u %u %d %s %016" PRIx64 " %" PRId64 "\n", c->header.stamp.sec,
                      c->header.stamp.nanosec, c->height, c->width, c->point_step, c->row_step, c->is_dense ? 1 : 0,
                      fields.empty() ? "-" : fields.c_str(), fnv1a64(c->data._buffer, c->data._length), now);
          ++got_clouds;
        }
      }
      std::fflush(stdout);
    }
    // Acknowledgements answer the writer's heartbeats (every 100 ms): leaving at once would make a
    // writer waiting for them (wait_for_acknowledgments) wait until it notices the reader is gone.
    dds_sleepfor(static_cast<dds_duration_t>(linger_s * 1e9));
    cleanup();
    return 0;
  } catch (const Fail& f) {
    std::fprintf(stderr, "qdslam-cyclone-sub: %s\n", f.what.c_str());
    cleanup();
    return 1;
  }
}
