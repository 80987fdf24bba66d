// A client of the OpenIGTLink endpoint written against the OpenIGTLink library alone (its
// ClientSocket and message classes, with CRC checks), as 3D Slicer's OpenIGTLinkIF reads the
// server: nothing of our packing code is used to read what the server sends. For the tests
// (tests/igtl) and qdslam-bench-igtl.
#pragma once

#include <arpa/inet.h>
#include <igtlClientSocket.h>
#include <igtlImageMessage.h>
#include <igtlMessageHeader.h>
#include <igtlPolyDataMessage.h>
#include <igtlStatusMessage.h>
#include <igtlStringMessage.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/base/stage_clock.hpp"

namespace qdslam::server {

struct ReceivedCloud {
  std::string device;
  int points = 0;
  int vertices = 0, lines = 0;
  std::vector<std::array<float, 3>> first;    // up to 10 points
  std::vector<std::array<float, 3>> colours;  // the "RGB" point scalar of those, when sent
  bool has_colour = false;
};

struct Received {
  std::vector<std::array<float, 16>> transforms;  // row-major 4x4, in arrival order
  std::vector<double> transform_stamps;
  std::vector<double> transform_received;       // steady clock (s) when each was unpacked
  double cloud_received = 0.0;                  // steady clock (s) when the newest POLYDATA was unpacked
  std::map<std::string, int> count;             // per type
  std::map<std::string, ReceivedCloud> clouds;  // newest per device
  int image_width = 0, image_height = 0, image_components = 0;
  std::array<unsigned char, 3> image_first_pixel{};
  std::string last_string;
  int last_status_code = -1;
  int crc_failures = 0;
  bool closed = false;  // the server ended the connection
};

// Polls `done` every 2 ms until it holds; false once `timeout` has passed. For what is seen only
// from outside the endpoint (its client count, what a client received).
inline bool poll_until(const std::function<bool()>& done,
                       std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

// A bare TCP connection to 127.0.0.1:port (-1 when it fails): a peer that sends garbage, or one
// that connects and never reads.
inline int connect_raw_peer(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (fd >= 0 && ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) return fd;
  if (fd >= 0) ::close(fd);
  return -1;
}

class IgtlLibraryClient {
 public:
  // Connects (false when that fails) and reads on its own thread until close() or the server hangs up.
  bool connect(int port) {
    socket_ = igtl::ClientSocket::New();
    if (socket_->ConnectToServer("127.0.0.1", port) != 0) return false;
    thread_ = std::thread([this] { loop(); });
    return true;
  }
  ~IgtlLibraryClient() { close(); }
  void close() {
    stop_ = true;
    if (socket_) socket_->CloseSocket();
    if (thread_.joinable()) thread_.join();
  }
  // Sends a query (GET_TRANS, GET_POLYDATA, GET_IMAGE, GET_STATUS) for `device` ("" = any).
  bool query(const std::string& type, const std::string& device) {
    igtl::MessageBase::Pointer m;
    if (type == "GET_TRANS") m = igtl::GetTransformMessage::New();
    if (type == "GET_POLYDATA") m = igtl::GetPolyDataMessage::New();
    if (type == "GET_IMAGE") m = igtl::GetImageMessage::New();
    if (type == "GET_STATUS") m = igtl::GetStatusMessage::New();
    if (!m || !socket_) return false;
    m->SetDeviceName(device.c_str());
    m->Pack();
    return socket_->Send(m->GetPackPointer(), m->GetPackSize()) != 0;
  }
  Received copy() const {
    std::lock_guard lock(mutex_);
    return r_;
  }
  // Waits until `done(received)` holds; false after `timeout`.
  template <class F>
  bool wait_for(F done, std::chrono::milliseconds timeout = std::chrono::seconds(20)) const {
    return poll_until(
        [&] {
          std::lock_guard lock(mutex_);
          return done(r_);
        },
        timeout);
  }

 private:
  template <class M>
  typename M::Pointer body(const igtl::MessageHeader::Pointer& header) {
    auto m = M::New();
    m->SetMessageHeader(header);
    m->AllocatePack();
    if (socket_->Receive(m->GetPackBodyPointer(), m->GetPackBodySize()) != m->GetPackBodySize()) return nullptr;
    if (!(m->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) {
      std::lock_guard lock(mutex_);
      ++r_.crc_failures;
      return nullptr;
    }
    return m;
  }

  void loop() {
    while (!stop_) {
      auto header = igtl::MessageHeader::New();
      header->InitPack();
      if (socket_->Receive(header->GetPackPointer(), header->GetPackSize()) != header->GetPackSize()) break;
      header->Unpack();
      const std::string type = header->GetDeviceType();
      if (type == "TRANSFORM") {
        auto m = body<igtl::TransformMessage>(header);
        if (!m) break;
        igtl::Matrix4x4 M;
        m->GetMatrix(M);
        std::array<float, 16> a{};
        for (int i = 0; i < 4; ++i)
          for (int j = 0; j < 4; ++j) a[static_cast<std::size_t>(4 * i + j)] = M[i][j];
        auto ts = igtl::TimeStamp::New();
        m->GetTimeStamp(ts);
        std::lock_guard lock(mutex_);
        r_.transforms.push_back(a);
        r_.transform_stamps.push_back(ts->GetTimeStamp());
        r_.transform_received.push_back(steady_seconds());
        ++r_.count[type];
      } else if (type == "POLYDATA") {
        auto m = body<igtl::PolyDataMessage>(header);
        if (!m) break;
        ReceivedCloud c;
        c.device = m->GetDeviceName();
        if (m->GetPoints()) c.points = m->GetPoints()->GetNumberOfPoints();
        if (m->GetVertices()) c.vertices = static_cast<int>(m->GetVertices()->GetNumberOfCells());
        if (m->GetLines()) c.lines = static_cast<int>(m->GetLines()->GetNumberOfCells());
        igtl::PolyDataAttribute* rgba = nullptr;
        for (int k = 0; k < m->GetNumberOfAttributes(); ++k) {
          igtl::PolyDataAttribute* a = m->GetAttribute(static_cast<unsigned>(k));
          if (a->GetType() == igtl::PolyDataAttribute::POINT_SCALAR && a->GetNumberOfComponents() == 3 &&
              std::string(a->GetName()) == "RGB")
            rgba = a;
        }
        c.has_colour = rgba != nullptr;
        for (int i = 0; i < std::min(c.points, 10); ++i) {
          std::array<float, 3> p{};
          m->GetPoints()->GetPoint(static_cast<unsigned>(i), p.data());
          c.first.push_back(p);
          if (rgba) {
            std::array<float, 3> col{};
            rgba->GetNthData(static_cast<unsigned>(i), col.data());
            c.colours.push_back(col);
          }
        }
        std::lock_guard lock(mutex_);
        r_.clouds[c.device] = c;
        r_.cloud_received = steady_seconds();
        ++r_.count[type];
      } else if (type == "IMAGE") {
        auto m = body<igtl::ImageMessage>(header);
        if (!m) break;
        int size[3];
        m->GetDimensions(size);
        const auto* px = static_cast<const unsigned char*>(m->GetScalarPointer());
        std::lock_guard lock(mutex_);
        r_.image_width = size[0];
        r_.image_height = size[1];
        r_.image_components = m->GetNumComponents();
        for (int k = 0; k < 3 && k < m->GetNumComponents(); ++k)
          r_.image_first_pixel[static_cast<std::size_t>(k)] = px[k];
        ++r_.count[type];
      } else if (type == "STRING") {
        auto m = body<igtl::StringMessage>(header);
        if (!m) break;
        std::lock_guard lock(mutex_);
        r_.last_string = m->GetString();
        ++r_.count[type];
      } else if (type == "STATUS") {
        auto m = body<igtl::StatusMessage>(header);
        if (!m) break;
        std::lock_guard lock(mutex_);
        r_.last_status_code = m->GetCode();
        ++r_.count[type];
      } else {
        socket_->Skip(header->GetBodySizeToRead(), 0);
        std::lock_guard lock(mutex_);
        ++r_.count[type];
      }
    }
    std::lock_guard lock(mutex_);
    r_.closed = true;
  }

  igtl::ClientSocket::Pointer socket_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  mutable std::mutex mutex_;
  Received r_;
};

}  // namespace qdslam::server
