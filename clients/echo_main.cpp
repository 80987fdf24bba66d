// qdslam-echo: prints what a qdslam server publishes (poses, status, keyframes, cloud summaries),
// one line per message, as text or JSON lines. Exit 0 when --count messages arrived (or, without
// --count, at --timeout / Ctrl-C), 2 when --count was not reached before --timeout, 1 on errors.
#include <atomic>
#include <cstdio>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>

#include "clients/dds_cli.hpp"
#include "core/base/error.hpp"
#include "transport/hugepage_malloc.hpp"
#include "transport/status_json.hpp"

using namespace qdslam;
using nlohmann::json;

namespace {

json pose_json(const StampedPose& p) {
  const Eigen::Vector3d t = p.T_w_c.translation();
  const Eigen::Quaterniond q(p.T_w_c.linear());
  return {{"topic", "camera_pose"}, {"stamp", p.timestamp}, {"position", {t.x(), t.y(), t.z()}},
          {"orientation_xyzw", {q.x(), q.y(), q.z(), q.w()}}};
}

std::string pose_text(const StampedPose& p) {
  const Eigen::Vector3d t = p.T_w_c.translation();
  const Eigen::Quaterniond q(p.T_w_c.linear());
  char buf[256];
  std::snprintf(buf, sizeof buf, "pose t=%.6f p=[%.6g %.6g %.6g] q_xyzw=[%.6f %.6f %.6f %.6f]", p.timestamp, t.x(),
                t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  return buf;
}

json status_topic_json(const transport::Status& s) {
  json j = transport::status_json(s);
  j["topic"] = "status";
  return j;
}

std::string status_text(const transport::Status& s) {
  std::string line = "status t=" + std::to_string(s.stamp) + " tracking=" + s.tracking_state;
  if (!s.tracking_reason.empty()) line += " (" + s.tracking_reason + ")";
  char buf[160];
  std::snprintf(buf, sizeof buf, " fps=%.1f keyframes=%u sparse=%llu dense=%llu", s.fps, s.keyframes,
                static_cast<unsigned long long>(s.sparse_points), static_cast<unsigned long long>(s.dense_points));
  line += buf;
  std::snprintf(buf, sizeof buf, " map=%llu maps=%u atlas=%u merged=%u loops=%u",
                static_cast<unsigned long long>(s.map_id), s.maps, s.maps_in_atlas, s.maps_merged, s.loops_closed);
  line += buf;
  line += " source=" + s.source_state + (s.source_message.empty() ? "" : " (" + s.source_message + ")");
  if (s.exploration_finished) line += " exploration_finished";
  if (s.dense_agreement >= 0.0) {
    std::snprintf(buf, sizeof buf, " held-out agreement=%.1f%% median=%.2f%% coverage=%.1f%%",
                  100.0 * s.dense_agreement, 100.0 * s.dense_median_relative, 100.0 * s.dense_coverage);
    line += buf;
  }
  for (const auto& st : s.stages) {
    std::snprintf(buf, sizeof buf, " | %s p50=%.1fms p99=%.1fms q=%u/%u dropped=%llu cpu=%.2fs", st.name.c_str(),
                  st.latency_p50_ms, st.latency_p99_ms, st.queue_depth, st.queue_capacity,
                  static_cast<unsigned long long>(st.dropped), st.cpu_s);
    line += buf;
  }
  return line;
}

json cloud_json(const char* topic, double stamp, const PointCloud& c) {
  json scalars = json::array();
  for (const auto& s : c.scalars) scalars.push_back(s.name);
  return {{"topic", topic}, {"stamp", stamp}, {"points", c.size()}, {"normals", c.has_normals()},
          {"colors", c.has_colors()}, {"scalars", scalars}};
}

std::string cloud_text(const char* topic, double stamp, const PointCloud& c) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(0), hi = lo;
  if (!c.empty()) {
    lo = hi = c.points.front();
    for (const auto& p : c.points) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s t=%.6f points=%zu%s%s bbox=[%.4g %.4g %.4g]..[%.4g %.4g %.4g]", topic, stamp,
                c.size(), c.has_normals() ? " normals" : "", c.has_colors() ? " rgb" : "", lo.x(), lo.y(), lo.z(),
                hi.x(), hi.y(), hi.z());
  std::string line = buf;
  for (const auto& s : c.scalars) line += " " + s.name;
  return line;
}

}  // namespace

int main(int argc, char** argv) {
  // Large clouds decode into huge pages (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  CLI::App app{"qdslam-echo: print what a qdslam server publishes (poses, status, keyframes, clouds)"};
  client::DdsCli dds;
  dds.add_to(app);
  std::string topic = "pose";
  long long count = 0;
  double timeout_s = 0;
  bool as_json = false;
  app.add_option("--topic", topic, "pose | status | keyframes | sparse_map | dense_cloud | all")
      ->check(CLI::IsMember({"pose", "status", "keyframes", "sparse_map", "dense_cloud", "all"}));
  app.add_option("--count", count, "stop after this many messages (0 = no limit)")->check(CLI::NonNegativeNumber);
  app.add_option("--timeout", timeout_s, "give up after this many seconds (0 = none); exit 2 if --count not reached")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--json", as_json, "one JSON object per line instead of text");
  CLI11_PARSE(app, argc, argv);

  client::StopSignal stop;
  try {
    // Declared before the subscriber: its callbacks use them until it is destroyed.
    std::mutex out;
    std::atomic<long long> seen{0};
    auto emit = [&](const json& j, const std::string& text) {
      {
        std::lock_guard lock(out);
        if (count > 0 && seen.load() >= count) return;
        std::cout << (as_json ? j.dump() : text) << std::endl;
        ++seen;
      }
      stop.notify();
    };
    transport::SlamSubscriber sub(dds.options, "qdslam-echo");
    const bool all = topic == "all";
    if (all || topic == "pose") sub.on_pose([&](const StampedPose& p) { emit(pose_json(p), pose_text(p)); });
    if (all || topic == "status")
      sub.on_status([&](const transport::Status& s) { emit(status_topic_json(s), status_text(s)); });
    if (all || topic == "keyframes")
      sub.on_keyframes([&](double stamp, const Trajectory& k) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "keyframes t=%.6f n=%zu", stamp, k.size());
        std::string text = buf;
        if (!k.empty()) text += " last: " + pose_text(k.back()).substr(5);
        emit({{"topic", "keyframes"}, {"stamp", stamp}, {"count", k.size()}}, text);
      });
    if (all || topic == "sparse_map")
      sub.on_sparse_map([&](double t, const PointCloud& c) { emit(cloud_json("sparse_map", t, c), cloud_text("sparse_map", t, c)); });
    if (all || topic == "dense_cloud")
      sub.on_dense_cloud([&](double t, const PointCloud& c) { emit(cloud_json("dense_cloud", t, c), cloud_text("dense_cloud", t, c)); });

    const bool done = stop.wait_until(client::deadline_after(timeout_s), [&] { return count > 0 && seen.load() >= count; });
    if (count > 0 && !done && !stop.stopped()) {
      std::cerr << "qdslam-echo: " << seen.load() << " of " << count << " messages within " << timeout_s << " s\n";
      return 2;
    }
    return 0;
  } catch (const Error& e) {
    std::cerr << "qdslam-echo: " << e.what() << "\n";
    return 1;
  }
}
