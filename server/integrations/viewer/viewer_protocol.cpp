#include "server/integrations/viewer/viewer_protocol.hpp"

#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>

#include "transport/status_json.hpp"

namespace qdslam::server::viewer_wire {
namespace {

using nlohmann::json;

template <class T>
void put(std::string& out, std::size_t at, T value) {
  static_assert(std::is_trivially_copyable_v<T>);
  std::memcpy(out.data() + at, &value, sizeof value);  // x86-64 and ARM64 are little-endian, like DataView's reads
}

std::string header(Kind kind, std::uint32_t count, double stamp, std::uint32_t a, std::uint32_t b,
                   std::size_t payload) {
  std::string out(kHeaderBytes + payload, '\0');
  put(out, 0, static_cast<std::uint32_t>(kind));
  put(out, 4, count);
  put(out, 8, stamp);
  put(out, 16, a);
  put(out, 20, b);
  return out;
}

}  // namespace

std::string hello(const std::string& mode, const std::string& title, const std::vector<CommandInfo>& commands,
                  int max_cloud_points) {
  json cmds = json::array();
  for (const auto& c : commands) cmds.push_back({{"name", c.name}, {"argument", c.argument}, {"doc", c.doc}});
  return json{{"type", "hello"},
              {"mode", mode},
              {"title", title},
              {"commands", std::move(cmds)},
              {"max_cloud_points", max_cloud_points}}
      .dump();
}

std::string status(const transport::Status& s) {
  json j = transport::status_json(s);
  j["type"] = "status";
  return j.dump();
}

std::string pose(double stamp, const SE3d& T) {
  json m = json::array();
  const Eigen::Matrix4d M = T.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m.push_back(M(r, c));
  return json{{"type", "pose"}, {"stamp", stamp}, {"T", std::move(m)}}.dump();
}

std::string path(double stamp, const Trajectory& keyframes) {
  json poses = json::array();
  for (const auto& p : keyframes) {
    const Eigen::Vector3d t = p.T_w_c.translation();
    const Eigen::Quaterniond q(p.T_w_c.linear());
    poses.push_back({t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()});
  }
  return json{{"type", "path"}, {"stamp", stamp}, {"poses", std::move(poses)}}.dump();
}

std::string reply(const transport::CommandReply& r, std::uint64_t id) {
  return json{{"type", "reply"}, {"id", id}, {"ok", r.ok}, {"message", r.message}, {"payload", r.payload}}.dump();
}

std::string cloud(Kind kind, double stamp, const PointCloud& c, std::size_t max_points) {
  const std::size_t n = c.size();
  const std::size_t stride = (max_points == 0 || n <= max_points) ? 1 : (n + max_points - 1) / max_points;
  const std::size_t m = (n + stride - 1) / stride;
  std::string out = header(kind, static_cast<std::uint32_t>(m), stamp, static_cast<std::uint32_t>(n), 0, m * 15);
  auto* xyz = reinterpret_cast<float*>(out.data() + kHeaderBytes);
  auto* rgb = reinterpret_cast<std::uint8_t*>(out.data() + kHeaderBytes + m * 12);
  const bool colored = c.has_colors();
  for (std::size_t i = 0, k = 0; i < n; i += stride, ++k) {
    std::memcpy(xyz + 3 * k, c.points[i].data(), 12);
    if (colored) {
      std::memcpy(rgb + 3 * k, c.colors[i].data(), 3);
    } else {
      std::fill_n(rgb + 3 * k, 3, std::uint8_t{200});
    }
  }
  return out;
}

std::string frame(double stamp, int width, int height, const std::vector<cv::Point2f>& features,
                  const std::vector<unsigned char>& jpeg) {
  const std::size_t nf = features.size();
  std::string out = header(Kind::kFrame, static_cast<std::uint32_t>(nf), stamp, static_cast<std::uint32_t>(width),
                           static_cast<std::uint32_t>(height), nf * 8 + jpeg.size());
  auto* uv = reinterpret_cast<float*>(out.data() + kHeaderBytes);
  for (std::size_t i = 0; i < nf; ++i) {
    uv[2 * i] = features[i].x;
    uv[2 * i + 1] = features[i].y;
  }
  if (!jpeg.empty()) std::memcpy(out.data() + kHeaderBytes + nf * 8, jpeg.data(), jpeg.size());
  return out;
}

ParsedCommand parse_command(const std::string& text) {
  ParsedCommand p;
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    p.error = "not a JSON object";
    return p;
  }
  if (j.contains("id") && j["id"].is_number_unsigned()) p.id = j["id"].get<std::uint64_t>();
  if (j.value("type", std::string()) != "command") {
    p.error = "unknown message type (expected \"command\")";
    return p;
  }
  if (!j.contains("command") || !j["command"].is_string() || j["command"].get<std::string>().empty()) {
    p.error = "a command message needs a non-empty string \"command\"";
    return p;
  }
  p.command.command = j["command"].get<std::string>();
  if (j.contains("argument")) {
    if (!j["argument"].is_string()) {
      p.error = "\"argument\" must be a string";
      return p;
    }
    p.command.argument = j["argument"].get<std::string>();
  }
  p.command.request_id = p.id;
  return p;
}

std::optional<BinaryHeader> read_header(const std::string& m) {
  if (m.size() < kHeaderBytes) return std::nullopt;
  BinaryHeader h;
  std::uint32_t kind = 0;
  std::memcpy(&kind, m.data(), 4);
  if (kind < 1 || kind > 3) return std::nullopt;
  h.kind = static_cast<Kind>(kind);
  std::memcpy(&h.count, m.data() + 4, 4);
  std::memcpy(&h.stamp, m.data() + 8, 8);
  std::memcpy(&h.a, m.data() + 16, 4);
  std::memcpy(&h.b, m.data() + 20, 4);
  return h;
}

}  // namespace qdslam::server::viewer_wire
