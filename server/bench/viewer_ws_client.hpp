// A browser stand-in for the browser view's server (server/integrations/viewer): a WebSocket
// client on Boost.Beast whose own I/O thread collects every message with its arrival time
// (asynchronous reads; writes are posted to that thread, so the stream is only used there).
// Used by qdslam-bench-viewer and the viewer tests. Header-only: Beast's cost stays in its users.
#pragma once

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <condition_variable>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "core/base/stage_clock.hpp"

namespace qdslam::server {

class ViewerWsClient {
 public:
  explicit ViewerWsClient(int port, bool read = true) : ws_(io_) {
    boost::beast::get_lowest_layer(ws_).connect(
        boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
    ws_.handshake("127.0.0.1", "/ws");
    ws_.read_message_max(0);  // no limit (Beast's default is 16 MB; browsers take large clouds)
    if (read) {
      read_next();
      thread_ = std::thread([this] { io_.run(); });
    }
  }
  ~ViewerWsClient() {
    if (!thread_.joinable()) return;
    boost::asio::post(io_, [this] {
      boost::beast::error_code ec;
      boost::beast::get_lowest_layer(ws_).close(ec);
    });
    thread_.join();
  }
  void send(const std::string& text, bool binary = false) {
    std::promise<void> done;
    boost::asio::post(io_, [&] {
      ws_.binary(binary);
      ws_.async_write(boost::asio::buffer(text), [&](boost::beast::error_code, std::size_t) { done.set_value(); });
    });
    done.get_future().wait();
  }
  // Waits until `pred(texts, binaries, closed)` holds; false after the timeout.
  template <class Pred>
  bool wait(Pred pred, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return pred(texts_, binaries_, closed_); });
  }
  std::vector<nlohmann::json> texts_of(const std::string& type) {
    std::lock_guard lock(mutex_);
    std::vector<nlohmann::json> out;
    for (const auto& t : texts_)
      if (type.empty() || t.value("type", "") == type) out.push_back(t);
    return out;
  }
  std::vector<std::string> binaries() {
    std::lock_guard lock(mutex_);
    return binaries_;
  }
  // When each message arrived (steady_seconds()), in the order of texts_of("") / binaries().
  std::vector<double> text_times() {
    std::lock_guard lock(mutex_);
    return text_times_;
  }
  std::vector<double> binary_times() {
    std::lock_guard lock(mutex_);
    return binary_times_;
  }

 private:
  void read_next() {
    ws_.async_read(in_, [this](boost::beast::error_code ec, std::size_t) {
      std::lock_guard lock(mutex_);
      if (ec) {
        closed_ = true;
        cv_.notify_all();
        return;
      }
      const std::string m = boost::beast::buffers_to_string(in_.data());
      in_.consume(in_.size());
      const double t = steady_seconds();
      if (ws_.got_text()) {
        texts_.push_back(nlohmann::json::parse(m));
        text_times_.push_back(t);
      } else {
        binaries_.push_back(m);
        binary_times_.push_back(t);
      }
      cv_.notify_all();
      read_next();
    });
  }
  boost::asio::io_context io_;
  boost::beast::websocket::stream<boost::asio::ip::tcp::socket> ws_;
  boost::beast::flat_buffer in_;
  std::thread thread_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<nlohmann::json> texts_;
  std::vector<std::string> binaries_;
  std::vector<double> text_times_, binary_times_;
  bool closed_ = false;
};

}  // namespace qdslam::server
