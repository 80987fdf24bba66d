// IgtlServer (see igtl_server.hpp).
#include "server/integrations/igtl_server.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/stage_clock.hpp"
#include "server/pipeline/stage_status.hpp"

namespace qdslam::server {
namespace {

// A client's message header announcing more than this is not taken for OpenIGTLink: what a
// navigation system sends the server (queries, a STATUS, a STRING) is small.
constexpr std::uint64_t kMaxIncomingBody = 16u << 20;
// Poses and state messages waiting for one client before the oldest is dropped (~2 s at 30 fps).
constexpr std::size_t kStreamDepth = 64;

std::string errno_text() { return std::strerror(errno); }

// Writes all of `n` bytes; false with `why` set when the socket failed or a write waited longer
// than the socket's send timeout (the client stopped reading).
bool write_all(int fd, const std::uint8_t* p, std::size_t n, int timeout_ms, std::string& why) {
  while (n > 0) {
    const ssize_t k = ::send(fd, p, n, MSG_NOSIGNAL);
    if (k > 0) {
      p += k;
      n -= static_cast<std::size_t>(k);
      continue;
    }
    if (k < 0 && errno == EINTR) continue;
    if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      why = "stopped reading (a write waited " + std::to_string(timeout_ms) + " ms)";
    } else {
      why = k < 0 ? "write failed (" + errno_text() + ")" : "closed the connection";
    }
    return false;
  }
  return true;
}

}  // namespace

struct IgtlServer::Client {
  int fd = -1;
  std::string peer;
  int timeout_ms = 0;
  std::atomic<bool> dead{false};
  std::mutex write_mutex;  // one message at a time on the socket (messages must not interleave)
  std::mutex why_mutex;
  std::string why;  // why a write failed
  std::array<std::unique_ptr<Stage<igtl_wire::Bytes>>, kChannels> out;
  // Reading: the header being assembled, then the body bytes still to skip.
  StageStats* writes = nullptr;  // the server's
  std::array<std::uint8_t, igtl_wire::kHeaderBytes> header{};
  std::size_t header_fill = 0;
  std::uint64_t skip = 0;

  void send(const igtl_wire::Bytes& m) {
    if (dead) return;
    std::string failure;
    {
      std::lock_guard lock(write_mutex);
      if (dead) return;
      const auto t0 = std::chrono::steady_clock::now();
      if (write_all(fd, m->data(), m->size(), timeout_ms, failure)) {
        writes->add_latency(ms_since(t0));
        writes->add_processed();
        return;
      }
    }
    {
      std::lock_guard lock(why_mutex);
      if (why.empty()) why = failure;
    }
    dead = true;
    ::shutdown(fd, SHUT_RDWR);  // the I/O thread sees the hang-up and drops the client
  }
  std::string failure() {
    std::lock_guard lock(why_mutex);
    return why;
  }
  // Reads what the client sent, on the I/O thread: false when the client is to be dropped (it
  // closed the connection, or sent garbage: `why` says what). Queries (GET_...) go to `on_query`.
  bool read(const std::function<void(const std::string& type, const std::string& device)>& on_query);

  // Ends the client's stages (a write in progress returns once the socket is shut down). On the
  // I/O thread, so that whichever thread lets go of the client last only closes its socket.
  void shut() {
    dead = true;
    ::shutdown(fd, SHUT_RDWR);
    for (auto& s : out)
      if (s) s->cancel();
  }
  ~Client() {
    shut();
    ::close(fd);
  }
};

bool IgtlServer::Client::read(const std::function<void(const std::string&, const std::string&)>& on_query) {
  std::array<std::uint8_t, 65536> buf;
  for (;;) {
    const ssize_t n = ::recv(fd, buf.data(), buf.size(), MSG_DONTWAIT);
    if (n == 0) return false;
    if (n < 0) return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR;
    std::size_t i = 0;
    const auto got = static_cast<std::size_t>(n);
    while (i < got) {
      if (skip > 0) {
        const std::size_t k = static_cast<std::size_t>(std::min<std::uint64_t>(skip, got - i));
        skip -= k;
        i += k;
        continue;
      }
      const std::size_t k = std::min(igtl_wire::kHeaderBytes - header_fill, got - i);
      std::memcpy(header.data() + header_fill, buf.data() + i, k);
      header_fill += k;
      i += k;
      if (header_fill < igtl_wire::kHeaderBytes) continue;
      header_fill = 0;
      const igtl_wire::HeaderCheck h = igtl_wire::check_header(header.data(), kMaxIncomingBody);
      if (!h.header) {
        std::lock_guard lock(why_mutex);
        why = "sent a message that is not OpenIGTLink (" + h.error + ")";
        return false;
      }
      skip = h.header->body_size;
      if (h.header->type.rfind("GET_", 0) == 0) {
        on_query(h.header->type, h.header->device);
      } else {
        log().debug("openigtlink: client {} sent {} '{}' ({} bytes), ignored", peer, h.header->type, h.header->device,
                    h.header->body_size);
      }
    }
  }
}

IgtlServer::IgtlServer(const OpenIgtlinkConfig& config) : config_(config) {
  const std::string where = config_.bind + ":" + std::to_string(config_.port);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(config_.port));
  if (inet_pton(AF_INET, config_.bind.c_str(), &addr.sin_addr) != 1)
    throw ConfigError("integrations.openigtlink.bind: '" + config_.bind + "' is not an IPv4 address");
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (listen_fd_ < 0) throw IoError("openigtlink: cannot create a socket: " + errno_text());
  const int one = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(listen_fd_, 8) != 0) {
    const std::string e = errno_text();
    ::close(listen_fd_);
    throw IoError("openigtlink: cannot listen on " + where + ": " + e + " (integrations.openigtlink.bind / port)");
  }
  socklen_t len = sizeof addr;
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  wake_fd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (wake_fd_ < 0) {
    ::close(listen_fd_);
    throw IoError("openigtlink: eventfd failed: " + errno_text());
  }
  const auto encoder = [](const char* name) {
    return StageOptions{name, LanePolicy::kLatestWins, 1, RunMode::kThreaded};
  };
  dense_ = std::make_unique<Stage<Stamped>>(encoder("igtl_dense"), [this](Stamped& s) {
    broadcast(kDense,
              igtl_wire::pack_points(config_.dense_device, s.stamp, *s.cloud,
                                     static_cast<std::size_t>(config_.max_cloud_points)),
              last_[kDense]);
  });
  sparse_ = std::make_unique<Stage<Stamped>>(encoder("igtl_sparse"), [this](Stamped& s) {
    broadcast(kSparse,
              igtl_wire::pack_points(config_.sparse_device, s.stamp, *s.cloud,
                                     static_cast<std::size_t>(config_.max_cloud_points)),
              last_[kSparse]);
  });
  path_ = std::make_unique<Stage<Stamped>>(encoder("igtl_path"), [this](Stamped& s) {
    broadcast(kPath, igtl_wire::pack_path(config_.path_device, s.stamp, s.path), last_[kPath]);
  });
  image_ = std::make_unique<Stage<Stamped>>(encoder("igtl_image"), [this](Stamped& s) {
    // Packed only while a client is connected: a client that connects later gets the next frame
    // (GET_IMAGE answers with the newest packed one).
    if (clients() == 0) return;
    broadcast(kImage, igtl_wire::pack_image(config_.image_device, s.stamp, s.image, config_.image_scale),
              last_[kImage]);
  });
  io_thread_ = std::thread([this] { io_loop(); });
  log().info(
      "openigtlink: listening on {}:{} (devices: {} TRANSFORM, {} / {} / {} POLYDATA, {} IMAGE, {} STRING "
      "and STATUS)",
      config_.bind, port_, config_.pose_device, config_.dense_device, config_.sparse_device, config_.path_device,
      config_.image_device, config_.status_device);
}

IgtlServer::~IgtlServer() {
  for (auto* s : {&dense_, &sparse_, &path_, &image_}) (*s)->cancel();
  const std::uint64_t one = 1;
  [[maybe_unused]] const auto n = ::write(wake_fd_, &one, sizeof one);
  if (io_thread_.joinable()) io_thread_.join();
  std::vector<std::shared_ptr<Client>> left;
  {
    std::lock_guard lock(clients_mutex_);
    left.swap(clients_);
  }
  left.clear();  // each client's stages end, its socket closes
  ::close(listen_fd_);
  ::close(wake_fd_);
}

std::size_t IgtlServer::clients() const {
  std::lock_guard lock(clients_mutex_);
  return clients_.size();
}

void IgtlServer::broadcast(Channel channel, igtl_wire::Bytes message, igtl_wire::Bytes& newest) {
  std::vector<std::shared_ptr<Client>> to;
  {
    std::lock_guard lock(clients_mutex_);
    newest = message;
    to = clients_;
  }
  for (const auto& c : to)
    if (!c->dead) c->out[channel]->post(message);
}

void IgtlServer::publish_pose(double stamp, const SE3d& T_map_camera) {
  if (clients() == 0) return;
  broadcast(kStream, igtl_wire::pack_transform(config_.pose_device, stamp, T_map_camera), last_pose_);
}

void IgtlServer::publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (cloud) dense_->post({stamp, std::move(cloud), {}, {}});
}

void IgtlServer::publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (cloud) sparse_->post({stamp, std::move(cloud), {}, {}});
}

void IgtlServer::publish_path(double stamp, const Trajectory& keyframes) {
  path_->post({stamp, nullptr, keyframes, {}});
}

void IgtlServer::publish_frame(double stamp, const cv::Mat& image) {
  if (!config_.send_image || image.empty()) return;
  if (frames_++ % static_cast<std::uint64_t>(config_.image_every) != 0) return;
  image_->post({stamp, nullptr, {}, image});
}

void IgtlServer::publish_state(double stamp, const std::string& tracking_state, const std::string& text) {
  if (clients() == 0) return;
  // OK while the pose is live; NOT_FOUND when tracking is lost (the scope's position is unknown);
  // NOT_READY before the map exists.
  const bool live = tracking_state == "OK" || tracking_state == "RELOCALIZED";
  const int code = live ? 1 : tracking_state == "LOST" ? 4 : 13;
  broadcast(kStream, igtl_wire::pack_string(config_.status_device, stamp, tracking_state + ": " + text), last_string_);
  broadcast(kStream, igtl_wire::pack_status(config_.status_device, stamp, code, tracking_state, text), last_status_);
}

transport::StageStatus IgtlServer::status() const {
  return stage_status(writes_, clients(), static_cast<std::size_t>(config_.max_clients));
}

bool IgtlServer::flush(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  const auto left = [&] {
    return std::max(std::chrono::milliseconds(0),
                    std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()));
  };
  for (auto* s : {&dense_, &sparse_, &path_, &image_})
    if (!(*s)->flush(left())) return false;
  std::vector<std::shared_ptr<Client>> to;
  {
    std::lock_guard lock(clients_mutex_);
    to = clients_;
  }
  for (const auto& c : to)
    for (auto& s : c->out)
      if (!s->flush(left())) return false;
  return true;
}

void IgtlServer::accept_client() {
  sockaddr_in peer{};
  socklen_t len = sizeof peer;
  const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&peer), &len, SOCK_CLOEXEC);
  if (fd < 0) {
    if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) log().warn("openigtlink: accept: {}", errno_text());
    return;
  }
  char ip[INET_ADDRSTRLEN] = "?";
  inet_ntop(AF_INET, &peer.sin_addr, ip, sizeof ip);
  const std::string name = std::string(ip) + ":" + std::to_string(ntohs(peer.sin_port));
  if (clients() >= static_cast<std::size_t>(config_.max_clients)) {
    log().warn("openigtlink: client {} refused: {} clients already (integrations.openigtlink.max_clients)", name,
               config_.max_clients);
    ::close(fd);
    return;
  }
  const int one = 1;
  ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);  // a pose is one small message
  timeval tv{config_.send_timeout_ms / 1000, (config_.send_timeout_ms % 1000) * 1000};
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  auto c = std::make_shared<Client>();
  c->fd = fd;
  c->peer = name;
  c->timeout_ms = config_.send_timeout_ms;
  c->writes = &writes_;
  const std::uint64_t id = ++next_client_;
  static constexpr std::array<const char*, kChannels> kNames = {"stream", "image", "sparse", "dense", "path"};
  for (int ch = 0; ch < kChannels; ++ch) {
    const bool stream = ch == kStream;
    Client* raw = c.get();
    c->out[static_cast<std::size_t>(ch)] = std::make_unique<Stage<igtl_wire::Bytes>>(
        StageOptions{"igtl client " + std::to_string(id) + " " + kNames[static_cast<std::size_t>(ch)],
                     stream ? LanePolicy::kDropOldest : LanePolicy::kLatestWins, stream ? kStreamDepth : 1,
                     RunMode::kThreaded},
        [raw](igtl_wire::Bytes& m) { raw->send(m); });
  }
  {
    std::lock_guard lock(clients_mutex_);
    clients_.push_back(c);
    // What a late subscriber of DDS's transient-local topics would get: the newest clouds and path.
    for (Channel ch : {kPath, kSparse, kDense})
      if (last_[ch]) c->out[ch]->post(last_[ch]);
  }
  log().info("openigtlink: client {} connected ({} now)", name, clients());
}

void IgtlServer::answer(Client& c, const std::string& type, const std::string& device) {
  std::vector<std::pair<Channel, igtl_wire::Bytes>> reply;
  {
    std::lock_guard lock(clients_mutex_);
    const auto asked = [&](const std::string& name) { return device.empty() || device == name; };
    if (type == "GET_TRANS" && asked(config_.pose_device) && last_pose_) reply.emplace_back(kStream, last_pose_);
    if (type == "GET_POLYDATA") {
      if (asked(config_.dense_device) && last_[kDense]) reply.emplace_back(kDense, last_[kDense]);
      if (asked(config_.sparse_device) && last_[kSparse]) reply.emplace_back(kSparse, last_[kSparse]);
      if (asked(config_.path_device) && last_[kPath]) reply.emplace_back(kPath, last_[kPath]);
    }
    if (type == "GET_IMAGE" && asked(config_.image_device) && last_[kImage]) reply.emplace_back(kImage, last_[kImage]);
    if (type == "GET_STATUS" && asked(config_.status_device) && last_status_) reply.emplace_back(kStream, last_status_);
    if (type == "GET_STRING" && asked(config_.status_device) && last_string_) reply.emplace_back(kStream, last_string_);
  }
  log().debug("openigtlink: client {} asked {} '{}': {} message(s)", c.peer, type, device, reply.size());
  for (auto& [channel, m] : reply) c.out[channel]->post(std::move(m));
}

void IgtlServer::drop(const std::shared_ptr<Client>& c, const std::string& why) {
  {
    std::lock_guard lock(clients_mutex_);
    std::erase(clients_, c);
  }
  c->shut();
  if (why.empty()) {
    log().info("openigtlink: client {} disconnected ({} left)", c->peer, clients());
  } else {
    ++dropped_clients_;
    writes_.add_dropped();
    log().warn("openigtlink: client {} {}: disconnected ({} left)", c->peer, why, clients());
  }
}

void IgtlServer::io_loop() {
  std::vector<pollfd> fds;
  std::vector<std::shared_ptr<Client>> polled;
  for (;;) {
    {
      std::lock_guard lock(clients_mutex_);
      polled = clients_;
    }
    fds.assign({{wake_fd_, POLLIN, 0}, {listen_fd_, POLLIN, 0}});
    for (const auto& c : polled) fds.push_back({c->fd, POLLIN, 0});
    if (::poll(fds.data(), fds.size(), 200) < 0 && errno != EINTR) {
      log().error("openigtlink: poll: {}", errno_text());
      return;
    }
    if (fds[0].revents) return;
    if (fds[1].revents & POLLIN) accept_client();
    for (std::size_t k = 0; k < polled.size(); ++k) {
      const auto& c = polled[k];
      bool keep = !c->dead;
      if (keep && (fds[k + 2].revents & (POLLIN | POLLHUP | POLLERR)))
        keep = c->read([&](const std::string& type, const std::string& device) { answer(*c, type, device); });
      if (!keep) drop(c, c->failure());
    }
  }
}

}  // namespace qdslam::server
