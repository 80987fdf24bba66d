#include "server/integrations/viewer/viewer_server.hpp"

#include <arpa/inet.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "core/base/error.hpp"
#include "core/base/log.hpp"
#include "core/base/stage.hpp"
#include "core/base/stage_stats.hpp"
#include "server/pipeline/stage_status.hpp"

#ifndef QDSLAM_VIEWER_SOURCE_DIR
#define QDSLAM_VIEWER_SOURCE_DIR ""
#endif
#ifndef QDSLAM_VIEWER_INSTALL_SUBDIR
#define QDSLAM_VIEWER_INSTALL_SUBDIR "share/qdslam/viewer"
#endif

namespace qdslam::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
namespace fs = std::filesystem;

struct OutMessage {
  std::string bytes;
  bool binary = false;
};
using Message = std::shared_ptr<const OutMessage>;

Message text_message(std::string s) { return std::make_shared<const OutMessage>(OutMessage{std::move(s), false}); }
Message binary_message(std::string s) { return std::make_shared<const OutMessage>(OutMessage{std::move(s), true}); }

// One latest-wins slot per kind, written in this order when several wait (the small and urgent
// first: a large cloud never holds back the state or the pose for more than its own write).
enum Slot { kStatus, kPose, kPath, kFrame, kSparse, kDense, kSlots };

// What a browser may send at most in one message (commands are short).
constexpr std::size_t kMaxIncoming = 64 * 1024;
constexpr std::size_t kMaxReplies = 64;

struct EncodeJob {
  double stamp = 0;
  std::shared_ptr<const PointCloud> cloud;
  Trajectory path;
  cv::Mat image;
  std::vector<cv::Point2f> features;
};

std::optional<std::string> read_file(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  if (!f) return std::nullopt;
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string executable_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

bool is_ipv4(const std::string& a) {
  in_addr addr{};
  return ::inet_pton(AF_INET, a.c_str(), &addr) == 1;
}

}  // namespace

void ViewerConfig::check() const {
  if (!is_ipv4(bind))
    throw ConfigError("config key 'integrations.viewer.bind': value '" + bind +
                      "' is not allowed (allowed: an IPv4 address of this host, e.g. 127.0.0.1 or 0.0.0.0)");
}

std::string find_web_root(const std::string& configured) {
  const auto has_page = [](const fs::path& d) { return fs::is_regular_file(d / "index.html"); };
  if (!configured.empty()) {
    if (!has_page(configured))
      throw IoError("viewer: web_root '" + configured + "' holds no index.html (the page of the browser view)");
    return configured;
  }
  std::vector<std::string> searched;
  const std::string exe = executable_dir();
  if (!exe.empty()) searched.push_back((fs::path(exe) / ".." / QDSLAM_VIEWER_INSTALL_SUBDIR).lexically_normal());
  if (std::string(QDSLAM_VIEWER_SOURCE_DIR).size()) searched.emplace_back(QDSLAM_VIEWER_SOURCE_DIR);
  for (const auto& d : searched)
    if (has_page(d)) return d;
  std::string list;
  for (const auto& d : searched) list += (list.empty() ? "" : ", ") + d;
  throw IoError("viewer: the page (index.html) is in none of: " + list + "; set integrations.viewer.web_root");
}

struct ViewerServer::Impl {
  class WsSession;
  class HttpSession;

  Impl(const ViewerConfig& config, std::string mode_in, std::string title_in);
  ~Impl();

  void start();
  void accept();
  void broadcast(Slot slot, Message m);
  void add_pending(std::ptrdiff_t n);
  http::response<http::string_body> respond(const http::request<http::string_body>& req) const;

  const ViewerConfig& cfg;
  const std::string web_root;
  const std::string mode, title;
  // Touched only on the I/O thread (after start()), and by the sessions' destructors, which run
  // there or while io is destroyed below: declared before io so that they outlive it.
  std::set<WsSession*> sessions;
  std::array<Message, kSlots> newest;
  std::string status_json = "{}";
  std::uint64_t next_id = 0;
  // Messages queued in or being written to sessions (flush() waits for 0).
  std::mutex pending_mutex;
  std::condition_variable pending_cv;
  std::ptrdiff_t pending = 0;

  std::atomic<std::size_t> client_count{0};
  std::atomic<std::uint64_t> dropped{0};
  StageStats writes{"viewer"};
  std::atomic<std::int64_t> last_frame_ns{0};

  CommandHandler handler;
  std::string hello;

  net::io_context io{1};
  tcp::acceptor acceptor{io};
  int port = 0;
  std::unique_ptr<Stage<EncodeJob>> dense, sparse, path, frame;
  struct CommandJob {
    std::weak_ptr<WsSession> from;
    viewer_wire::ParsedCommand parsed;
  };
  std::unique_ptr<Stage<CommandJob>> command_stage;
  std::thread io_thread;
};

// One browser's WebSocket. Lives on the I/O thread; its handlers hold it alive.
class ViewerServer::Impl::WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(Impl& impl, tcp::socket socket, std::uint64_t id)
      : impl_(impl), ws_(std::move(socket)), timer_(impl.io), id_(id) {}
  ~WsSession() {
    if (registered_) {
      impl_.sessions.erase(this);
      impl_.client_count = impl_.sessions.size();
    }
    impl_.add_pending(-static_cast<std::ptrdiff_t>(queued_ + (writing_ ? 1 : 0)));
  }

  void start(http::request<http::string_body> req) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& r) { r.set(http::field::server, "qdslam-viewer"); }));
    ws_.read_message_max(kMaxIncoming);
    ws_.auto_fragment(false);  // a cloud goes as one frame: no per-4-KB frame headers
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) { self->on_accept(ec); });
  }

  void offer(Slot slot, const Message& m) {
    if (!open_) return;
    auto& s = slots_[static_cast<std::size_t>(slot)];
    if (!s) {
      ++queued_;
      impl_.add_pending(1);
    }
    s = m;
    pump();
  }
  void reply(const Message& m) {
    if (!open_) return;
    if (replies_.size() >= kMaxReplies) return;  // a browser that floods commands loses replies, nothing else
    replies_.push_back(m);
    ++queued_;
    impl_.add_pending(1);
    pump();
  }
  void close(const std::string& why) {
    if (closed_) return;
    closed_ = true;
    open_ = false;
    if (!why.empty()) {
      log().warn("viewer: browser {} disconnected: {}", id_, why);
      impl_.dropped++;
      impl_.writes.add_dropped();
    }
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().shutdown(tcp::socket::shutdown_both, ec);
    beast::get_lowest_layer(ws_).socket().close(ec);
    timer_.cancel();
  }

 private:
  void on_accept(beast::error_code ec) {
    if (ec) {
      log().debug("viewer: WebSocket handshake failed: {}", ec.message());
      return;
    }
    if (impl_.sessions.size() >= static_cast<std::size_t>(impl_.cfg.max_clients)) {
      close("more than max_clients browsers");
      return;
    }
    impl_.sessions.insert(this);
    impl_.client_count = impl_.sessions.size();
    registered_ = true;
    open_ = true;
    log().info("viewer: browser {} connected ({} connected)", id_, impl_.sessions.size());
    reply(text_message(impl_.hello));
    for (std::size_t k = 0; k < kSlots; ++k)
      if (impl_.newest[k]) offer(static_cast<Slot>(k), impl_.newest[k]);
    read();
  }

  void read() {
    ws_.async_read(in_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
  }
  void on_read(beast::error_code ec) {
    if (ec) {
      if (ec == websocket::error::closed || ec == net::error::operation_aborted || ec == net::error::eof ||
          ec == net::error::connection_reset || closed_) {
        if (!closed_) log().info("viewer: browser {} left", id_);
        close("");
      } else {
        close("bad WebSocket input: " + ec.message());
      }
      return;
    }
    if (!ws_.got_text()) {
      close("sent a binary message (only JSON commands are read)");
      return;
    }
    const std::string text = beast::buffers_to_string(in_.data());
    in_.consume(in_.size());
    auto parsed = viewer_wire::parse_command(text);
    if (!parsed.error.empty() || !impl_.handler) {
      transport::CommandReply r;
      r.message = !parsed.error.empty() ? "not a command: " + parsed.error : "this view takes no commands";
      reply(text_message(viewer_wire::reply(r, parsed.id)));
    } else {
      parsed.command.client_id = "viewer-" + std::to_string(id_);
      if (!impl_.command_stage->post(CommandJob{weak_from_this(), std::move(parsed)})) {
        transport::CommandReply r;
        r.message = "the viewer is shutting down";
        reply(text_message(viewer_wire::reply(r, parsed.id)));
      }
    }
    read();
  }

  void pump() {
    if (writing_ || !open_) return;
    Message next;
    if (!replies_.empty()) {
      next = std::move(replies_.front());
      replies_.pop_front();
    } else {
      for (auto& s : slots_)
        if (s) {
          next = std::move(s);
          s.reset();
          break;
        }
    }
    if (!next) return;
    --queued_;
    writing_ = std::move(next);
    write_started_ = std::chrono::steady_clock::now();
    ws_.binary(writing_->binary);
    timer_.expires_after(std::chrono::milliseconds(impl_.cfg.send_timeout_ms));
    timer_.async_wait([weak = weak_from_this(), ms = impl_.cfg.send_timeout_ms](beast::error_code ec) {
      if (ec) return;
      if (auto self = weak.lock())
        self->close("a message waited " + std::to_string(ms) + " ms to be taken (send_timeout_ms)");
    });
    ws_.async_write(net::buffer(writing_->bytes),
                    [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_write(ec); });
  }
  void on_write(beast::error_code ec) {
    timer_.cancel();
    writing_.reset();
    impl_.add_pending(-1);
    if (ec) {
      if (!closed_) close(ec == net::error::broken_pipe || ec == net::error::connection_reset ? "" : ec.message());
      return;
    }
    impl_.writes.add_latency(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - write_started_).count());
    impl_.writes.add_processed();
    pump();
  }

  Impl& impl_;
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer in_;
  net::steady_timer timer_;
  const std::uint64_t id_;
  std::array<Message, kSlots> slots_;
  std::deque<Message> replies_;
  std::size_t queued_ = 0;  // in slots_ and replies_
  Message writing_;
  std::chrono::steady_clock::time_point write_started_;
  bool registered_ = false, open_ = false, closed_ = false;
};

// One HTTP connection: serves the page's files and /api/status, or hands an upgrade to /ws over
// to a WsSession.
class ViewerServer::Impl::HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(Impl& impl, tcp::socket socket) : impl_(impl), stream_(std::move(socket)) {}
  void read() {
    parser_.emplace();
    parser_->header_limit(16 * 1024);
    parser_->body_limit(kMaxIncoming);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
  }

 private:
  void on_read(beast::error_code ec) {
    if (ec) {
      if (ec != http::error::end_of_stream && ec != beast::error::timeout && ec != net::error::eof)
        log().debug("viewer: HTTP request dropped: {}", ec.message());
      beast::error_code ignored;
      stream_.socket().shutdown(tcp::socket::shutdown_both, ignored);
      return;
    }
    http::request<http::string_body> req = parser_->release();
    if (websocket::is_upgrade(req)) {
      const std::string target(req.target());
      if (target != "/ws") {
        send(error_response(req, http::status::not_found, "the WebSocket is at /ws"));
        return;
      }
      if (impl_.sessions.size() >= static_cast<std::size_t>(impl_.cfg.max_clients)) {
        log().warn("viewer: a browser was refused: {} connected (max_clients)", impl_.sessions.size());
        send(error_response(req, http::status::service_unavailable, "too many browsers connected (max_clients)"));
        return;
      }
      stream_.expires_never();
      auto ws = std::make_shared<WsSession>(impl_, stream_.release_socket(), ++impl_.next_id);
      ws->start(std::move(req));
      return;
    }
    send(impl_.respond(req));
  }
  static http::response<http::string_body> error_response(const http::request<http::string_body>& req,
                                                          http::status status, const std::string& why) {
    http::response<http::string_body> res{status, req.version()};
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.keep_alive(false);
    res.body() = why + "\n";
    res.prepare_payload();
    return res;
  }
  void send(http::response<http::string_body> res) {
    auto sp = std::make_shared<http::response<http::string_body>>(std::move(res));
    http::async_write(stream_, *sp, [self = shared_from_this(), sp](beast::error_code ec, std::size_t) {
      if (!ec && sp->keep_alive()) {
        self->read();
        return;
      }
      beast::error_code ignored;
      self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    });
  }

  Impl& impl_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

ViewerServer::Impl::Impl(const ViewerConfig& config, std::string mode_in, std::string title_in)
    : cfg(config), web_root(find_web_root(config.web_root)), mode(std::move(mode_in)), title(std::move(title_in)) {
  hello = viewer_wire::hello(mode, title, {}, cfg.max_cloud_points);  // no buttons until set_commands()
  beast::error_code ec;
  net::ip::address_v4 address = net::ip::make_address_v4(cfg.bind, ec);
  if (ec) throw IoError("viewer: '" + cfg.bind + "' is not an IPv4 address (integrations.viewer.bind)");
  const tcp::endpoint endpoint(address, static_cast<unsigned short>(cfg.port));
  const auto fail = [&](const char* what) {
    throw IoError("viewer: cannot listen on " + cfg.bind + ":" + std::to_string(cfg.port) + " (" + what +
                  "): " + ec.message());
  };
  if (acceptor.open(endpoint.protocol(), ec)) fail("open");
  if (acceptor.set_option(net::socket_base::reuse_address(true), ec)) fail("reuse_address");
  if (acceptor.bind(endpoint, ec)) fail("bind");
  if (acceptor.listen(net::socket_base::max_listen_connections, ec)) fail("listen");
  port = acceptor.local_endpoint().port();

  const auto encoder = [](const char* name) {
    return StageOptions{name, LanePolicy::kLatestWins, 1, RunMode::kThreaded};
  };
  const auto max_dense = static_cast<std::size_t>(cfg.max_cloud_points);
  const auto max_sparse = static_cast<std::size_t>(cfg.max_sparse_points);
  dense = std::make_unique<Stage<EncodeJob>>(encoder("viewer_dense"), [this, max_dense](EncodeJob& j) {
    broadcast(kDense, binary_message(viewer_wire::cloud(viewer_wire::Kind::kDense, j.stamp, *j.cloud, max_dense)));
  });
  sparse = std::make_unique<Stage<EncodeJob>>(encoder("viewer_sparse"), [this, max_sparse](EncodeJob& j) {
    broadcast(kSparse, binary_message(viewer_wire::cloud(viewer_wire::Kind::kSparse, j.stamp, *j.cloud, max_sparse)));
  });
  path = std::make_unique<Stage<EncodeJob>>(encoder("viewer_path"), [this](EncodeJob& j) {
    broadcast(kPath, text_message(viewer_wire::path(j.stamp, j.path)));
  });
  frame = std::make_unique<Stage<EncodeJob>>(encoder("viewer_frame"), [this](EncodeJob& j) {
    cv::Mat small;
    const double s = cfg.image_scale;
    if (s < 1.0) {
      cv::resize(j.image, small, cv::Size(), s, s, cv::INTER_AREA);
    } else {
      small = j.image;
    }
    for (auto& f : j.features) f *= static_cast<float>(small.cols) / static_cast<float>(j.image.cols);
    std::vector<unsigned char> jpeg;
    cv::imencode(".jpg", small, jpeg, {cv::IMWRITE_JPEG_QUALITY, cfg.jpeg_quality});
    broadcast(kFrame, binary_message(viewer_wire::frame(j.stamp, small.cols, small.rows, j.features, jpeg)));
  });
  command_stage = std::make_unique<Stage<CommandJob>>(
      StageOptions{"viewer_commands", LanePolicy::kBlocking, 16, RunMode::kThreaded}, [this](CommandJob& job) {
        transport::CommandReply r;
        try {
          r = handler(job.parsed.command);
        } catch (const std::exception& e) {
          r.ok = false;
          r.message = e.what();
        }
        Message m = text_message(viewer_wire::reply(r, job.parsed.id));
        net::post(io, [from = job.from, m] {
          if (auto s = from.lock()) s->reply(m);
        });
      });
}

ViewerServer::Impl::~Impl() {
  for (auto* s : {&dense, &sparse, &path, &frame}) (*s)->cancel();
  command_stage->cancel();
  io.stop();
  if (io_thread.joinable()) io_thread.join();
}

void ViewerServer::Impl::start() {
  accept();
  io_thread = std::thread([this] {
    try {
      io.run();
    } catch (const std::exception& e) {
      log().error("viewer: I/O thread ended: {}", e.what());
    }
  });
}

void ViewerServer::Impl::accept() {
  acceptor.async_accept([this](beast::error_code ec, tcp::socket socket) {
    if (ec) {
      if (ec == net::error::operation_aborted) return;
      log().warn("viewer: accept: {}", ec.message());
    } else {
      std::make_shared<HttpSession>(*this, std::move(socket))->read();
    }
    accept();
  });
}

void ViewerServer::Impl::broadcast(Slot slot, Message m) {
  net::post(io, [this, slot, m = std::move(m)] {
    newest[slot] = m;
    if (slot == kStatus) status_json = m->bytes;
    for (auto* s : sessions) s->offer(slot, m);
  });
}

void ViewerServer::Impl::add_pending(std::ptrdiff_t n) {
  if (n == 0) return;
  std::lock_guard lock(pending_mutex);
  pending += n;
  if (pending <= 0) pending_cv.notify_all();
}

http::response<http::string_body> ViewerServer::Impl::respond(const http::request<http::string_body>& req) const {
  std::string target(req.target());
  if (const auto q = target.find('?'); q != std::string::npos) target.resize(q);
  http::response<http::string_body> res{http::status::ok, req.version()};
  res.set(http::field::server, "qdslam-viewer");
  res.keep_alive(req.keep_alive());
  const auto finish = [&](http::status st, const char* type, std::string body) {
    res.result(st);
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "no-cache");
    res.body() = std::move(body);
    res.prepare_payload();
    if (req.method() == http::verb::head) res.body().clear();  // the length of what GET would send, no body
    return res;
  };
  if (req.method() != http::verb::get && req.method() != http::verb::head) {
    res.set(http::field::allow, "GET, HEAD");
    return finish(http::status::method_not_allowed, "text/plain", "only GET and HEAD\n");
  }
  if (target == "/api/status") return finish(http::status::ok, "application/json", status_json);
  if (target == "/favicon.ico") return finish(http::status::no_content, "image/x-icon", std::string());
  // Only these files exist here: no path from the request ever reaches the file system.
  struct Route {
    const char* target;
    fs::path file;
    const char* type;
  };
  const fs::path three(cfg.three_dir);
  const Route routes[] = {
      {"/", fs::path(web_root) / "index.html", "text/html; charset=utf-8"},
      {"/index.html", fs::path(web_root) / "index.html", "text/html; charset=utf-8"},
      {"/viewer.js", fs::path(web_root) / "viewer.js", "text/javascript; charset=utf-8"},
      {"/viewer.css", fs::path(web_root) / "viewer.css", "text/css; charset=utf-8"},
      {"/three/build/three.module.js", three / "build" / "three.module.js", "text/javascript; charset=utf-8"},
      {"/three/examples/jsm/controls/OrbitControls.js", three / "examples" / "jsm" / "controls" / "OrbitControls.js",
       "text/javascript; charset=utf-8"},
  };
  for (const auto& r : routes) {
    if (target != r.target) continue;
    auto body = read_file(r.file);
    // Debian's libjs-three has three.module.js both at the top and under build/.
    if (!body && target == "/three/build/three.module.js") body = read_file(three / "three.module.js");
    if (!body) {
      log().warn("viewer: {} is missing (for {})", r.file.string(), target);
      return finish(http::status::not_found, "text/plain", r.file.string() + " is missing on the server\n");
    }
    return finish(http::status::ok, r.type, std::move(*body));
  }
  return finish(http::status::not_found, "text/plain", "not found\n");
}

ViewerServer::ViewerServer(const ViewerConfig& config, std::string mode, std::string title)
    : config_(config), impl_(std::make_unique<Impl>(config_, std::move(mode), std::move(title))) {
  impl_->start();
  log().info("viewer: browser view at {}", url());
}

ViewerServer::~ViewerServer() = default;

int ViewerServer::port() const { return impl_->port; }

std::string ViewerServer::url() const {
  const std::string host = config_.bind == "0.0.0.0" ? "127.0.0.1" : config_.bind;
  return "http://" + host + ":" + std::to_string(impl_->port) + "/";
}

std::size_t ViewerServer::clients() const { return impl_->client_count; }
std::uint64_t ViewerServer::clients_dropped() const { return impl_->dropped; }

transport::StageStatus ViewerServer::status() const {
  return stage_status(impl_->writes, clients(), static_cast<std::size_t>(config_.max_clients));
}

void ViewerServer::set_commands(const std::vector<viewer_wire::CommandInfo>& commands, CommandHandler handler) {
  std::string hello =
      viewer_wire::hello(impl_->mode, impl_->title, handler ? commands : std::vector<viewer_wire::CommandInfo>{},
                         config_.max_cloud_points);
  std::promise<void> done;
  net::post(impl_->io, [&] {
    impl_->handler = std::move(handler);
    impl_->hello = std::move(hello);
    done.set_value();
  });
  done.get_future().wait();
}

void ViewerServer::publish_pose(double stamp, const SE3d& T) {
  impl_->broadcast(kPose, text_message(viewer_wire::pose(stamp, T)));
}

void ViewerServer::publish_path(double stamp, const Trajectory& keyframes) {
  impl_->path->post(EncodeJob{stamp, nullptr, keyframes, {}, {}});
}

void ViewerServer::publish_sparse_map(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (cloud) impl_->sparse->post(EncodeJob{stamp, std::move(cloud), {}, {}, {}});
}

void ViewerServer::publish_dense_cloud(double stamp, std::shared_ptr<const PointCloud> cloud) {
  if (cloud) impl_->dense->post(EncodeJob{stamp, std::move(cloud), {}, {}, {}});
}

void ViewerServer::publish_status(const transport::Status& s) {
  // The server's status has the viewer's row already (ViewerSink::add_stages); qdslam-view's not.
  const bool has_row =
      std::any_of(s.stages.begin(), s.stages.end(), [](const auto& st) { return st.name == "viewer"; });
  if (has_row) {
    impl_->broadcast(kStatus, text_message(viewer_wire::status(s)));
    return;
  }
  transport::Status with_self = s;
  with_self.stages.push_back(status());
  impl_->broadcast(kStatus, text_message(viewer_wire::status(with_self)));
}

void ViewerServer::publish_frame(double stamp, const cv::Mat& image, const std::vector<cv::Point2f>& features) {
  if (!config_.send_image || image.empty() || impl_->client_count == 0) return;
  const auto now = std::chrono::steady_clock::now().time_since_epoch();
  const auto now_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(now).count();
  const auto period_ns = static_cast<std::int64_t>(1e9 / config_.image_rate_hz);
  std::int64_t last = impl_->last_frame_ns.load();
  if (now_ns - last < period_ns || !impl_->last_frame_ns.compare_exchange_strong(last, now_ns)) return;
  impl_->frame->post(EncodeJob{stamp, nullptr, {}, image, features});
}

bool ViewerServer::flush(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  const auto left = [&] {
    return std::max(std::chrono::milliseconds(0),
                    std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()));
  };
  for (auto* s : {&impl_->dense, &impl_->sparse, &impl_->path, &impl_->frame})
    if (!(*s)->flush(left())) return false;
  // What the stages posted reaches the sessions on the I/O thread: wait for that, then for the writes.
  auto barrier = std::make_shared<std::promise<void>>();
  auto reached = barrier->get_future();
  net::post(impl_->io, [barrier] { barrier->set_value(); });
  if (reached.wait_for(left()) != std::future_status::ready) return false;
  std::unique_lock lock(impl_->pending_mutex);
  return impl_->pending_cv.wait_for(lock, left(), [&] { return impl_->pending <= 0; });
}

}  // namespace qdslam::server
