// V4l2Source (see v4l2_source.hpp).
#include "server/sources/v4l2_source.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>

#include "core/base/log.hpp"

namespace qdslam::server {
namespace {

int xioctl(int fd, unsigned long request, void* arg) {
  int r;
  do {
    r = ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}

std::string errno_text(int e) { return std::strerror(e); }

// Preference when pixel_format is auto: uncompressed formats first (no decode cost, no JPEG
// artefacts in the texture the matcher correlates), MJPEG when that is all the device streams.
constexpr std::array<PixelFormat, 8> kAutoOrder{PixelFormat::kYuyv,  PixelFormat::kNv12,  PixelFormat::kUyvy,
                                                PixelFormat::kBgr24, PixelFormat::kRgb24, PixelFormat::kBgrx32,
                                                PixelFormat::kMjpeg, PixelFormat::kGray8};

double seconds(const timespec& ts) { return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec); }

// Buffer timestamps are CLOCK_MONOTONIC; subscribers want wall-clock stamps (ROS headers).
double wall_clock_stamp(const v4l2_buffer& buf) {
  timespec now_real{}, now_mono{};
  clock_gettime(CLOCK_REALTIME, &now_real);
  clock_gettime(CLOCK_MONOTONIC, &now_mono);
  if ((buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) != V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC ||
      (buf.timestamp.tv_sec == 0 && buf.timestamp.tv_usec == 0)) {
    return seconds(now_real);
  }
  const double t = static_cast<double>(buf.timestamp.tv_sec) + 1e-6 * static_cast<double>(buf.timestamp.tv_usec);
  return seconds(now_real) - (seconds(now_mono) - t);
}

}  // namespace

V4l2Source::V4l2Source(V4l2Settings settings) : settings_(std::move(settings)) {
  wake_fd_ = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw IoError("v4l2 '" + settings_.device + "': eventfd failed: " + errno_text(errno));
}

V4l2Source::~V4l2Source() {
  close();
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

std::string V4l2Source::description() const {
  std::string d = "v4l2 " + settings_.device;
  if (!card_.empty()) d += " (" + card_ + ")";
  if (format_.width) {
    d += " " + std::to_string(format_.width) + "x" + std::to_string(format_.height) + " " + format_.pixel_format;
  }
  return d;
}

void V4l2Source::interrupt() {
  const std::uint64_t one = 1;
  [[maybe_unused]] const auto n = ::write(wake_fd_, &one, sizeof one);
}

void V4l2Source::lost(const std::string& why) {
  throw DeviceLostError("v4l2 device '" + settings_.device + "' lost: " + why);
}

void V4l2Source::open() {
  close();
  const std::string& dev = settings_.device;
  struct stat st {};
  if (::stat(dev.c_str(), &st) != 0) {
    if (errno == ENOENT) throw IoError("v4l2 device '" + dev + "' does not exist (is the camera plugged in?)");
    throw IoError("v4l2 device '" + dev + "': " + errno_text(errno));
  }
  if (!S_ISCHR(st.st_mode)) throw IoError("v4l2 device '" + dev + "' is not a character device");
  fd_ = ::open(dev.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) {
    const int e = errno;
    throw IoError("v4l2 device '" + dev + "' cannot be opened: " + errno_text(e) +
                  (e == EACCES ? " (is the user in the 'video' group?)" : ""));
  }
  try {
    v4l2_capability cap{};
    if (xioctl(fd_, VIDIOC_QUERYCAP, &cap) != 0) {
      throw IoError("v4l2 device '" + dev + "' is not a V4L2 device (VIDIOC_QUERYCAP: " + errno_text(errno) + ")");
    }
    card_ = reinterpret_cast<const char*>(cap.card);
    const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE)) {
      throw IoError("v4l2 device '" + dev + "' (" + card_ + ") is not a single-planar video capture device" +
                    ((caps & V4L2_CAP_VIDEO_CAPTURE_MPLANE)
                         ? " (it is multi-planar: use source.kind libcamera)"
                         : " (a metadata or output node? try the next /dev/videoN)"));
    }
    if (!(caps & V4L2_CAP_STREAMING)) {
      throw IoError("v4l2 device '" + dev + "' (" + card_ + ") does not support streaming I/O");
    }
    negotiate_format();
    start_streaming();
  } catch (...) {
    close();
    throw;
  }
  last_frame_ = std::chrono::steady_clock::now();
  log().info("v4l2: {} streaming", description());
}

void V4l2Source::negotiate_format() {
  const std::string& dev = settings_.device;
  offered_.clear();
  std::vector<PixelFormat> supported;
  for (std::uint32_t i = 0;; ++i) {
    v4l2_fmtdesc d{};
    d.index = i;
    d.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_ENUM_FMT, &d) != 0) break;
    offered_.push_back(fourcc_to_string(d.pixelformat));
    if (auto f = from_v4l2_code(d.pixelformat)) supported.push_back(*f);
  }
  std::string offered_text;
  for (const auto& o : offered_) offered_text += (offered_text.empty() ? "" : ", ") + o;

  PixelFormat want;
  if (settings_.pixel_format == "auto") {
    auto it = std::find_first_of(kAutoOrder.begin(), kAutoOrder.end(), supported.begin(), supported.end());
    if (it == kAutoOrder.end()) {
      throw IoError("v4l2 device '" + dev + "' offers no pixel format qdslam converts (it offers: " +
                    (offered_text.empty() ? "none" : offered_text) + "; supported: " + pixel_format_names() + ")");
    }
    want = *it;
  } else {
    const auto f = parse_pixel_format(settings_.pixel_format);
    if (!f) {
      throw ConfigError("config key 'source.pixel_format': value '" + settings_.pixel_format +
                        "' is not one of {auto, " + pixel_format_names() + "}");
    }
    want = *f;
  }

  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  fmt.fmt.pix.width = static_cast<std::uint32_t>(settings_.width);
  fmt.fmt.pix.height = static_cast<std::uint32_t>(settings_.height);
  fmt.fmt.pix.pixelformat = v4l2_code(want);
  fmt.fmt.pix.field = V4L2_FIELD_NONE;
  if (xioctl(fd_, VIDIOC_S_FMT, &fmt) != 0) {
    throw IoError("v4l2 device '" + dev + "': VIDIOC_S_FMT " + std::string(to_string(want)) + " " +
                  std::to_string(settings_.width) + "x" + std::to_string(settings_.height) +
                  " failed: " + errno_text(errno));
  }
  const auto got = from_v4l2_code(fmt.fmt.pix.pixelformat);
  if (!got || *got != want) {
    throw ConfigError("config key 'source.pixel_format': value '" + settings_.pixel_format + "' (" +
                      std::string(to_string(want)) + ") is refused by '" + dev + "', which chose " +
                      fourcc_to_string(fmt.fmt.pix.pixelformat) + " (it offers: " + offered_text + ")");
  }
  if (fmt.fmt.pix.field != V4L2_FIELD_NONE && fmt.fmt.pix.field != V4L2_FIELD_ANY) {
    log().warn("v4l2 {}: the device delivers interlaced frames (field order {}); tracking sees both fields as one", dev,
               fmt.fmt.pix.field);
  }
  pixel_format_ = want;
  format_.width = static_cast<int>(fmt.fmt.pix.width);
  format_.height = static_cast<int>(fmt.fmt.pix.height);
  format_.pixel_format = to_string(want);
  stride_ = fmt.fmt.pix.bytesperline ? fmt.fmt.pix.bytesperline : min_stride(want, format_.width);
  if (format_.width != settings_.width || format_.height != settings_.height) {
    log().warn("v4l2 {}: asked for {}x{}, the device gives {}x{}", dev, settings_.width, settings_.height,
               format_.width, format_.height);
  }

  format_.fps = 0.0;
  v4l2_streamparm parm{};
  parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(fd_, VIDIOC_G_PARM, &parm) == 0 && (parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME)) {
    if (settings_.fps > 0) {
      parm.parm.capture.timeperframe.numerator = 1000;
      parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(std::lround(settings_.fps * 1000.0));
      if (xioctl(fd_, VIDIOC_S_PARM, &parm) != 0) {
        log().warn("v4l2 {}: cannot set {} fps: {}", dev, settings_.fps, errno_text(errno));
      }
    }
    const auto& tpf = parm.parm.capture.timeperframe;
    if (tpf.numerator) format_.fps = static_cast<double>(tpf.denominator) / static_cast<double>(tpf.numerator);
  }
}

void V4l2Source::start_streaming() {
  const std::string& dev = settings_.device;
  v4l2_requestbuffers req{};
  req.count = static_cast<std::uint32_t>(settings_.buffers);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (xioctl(fd_, VIDIOC_REQBUFS, &req) != 0) {
    throw IoError("v4l2 device '" + dev + "': VIDIOC_REQBUFS (mmap) failed: " + errno_text(errno));
  }
  if (req.count < 2)
    throw IoError("v4l2 device '" + dev + "': the driver granted only " + std::to_string(req.count) +
                  " buffer(s), at least 2 are needed");
  for (std::uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = i;
    if (xioctl(fd_, VIDIOC_QUERYBUF, &buf) != 0) {
      throw IoError("v4l2 device '" + dev + "': VIDIOC_QUERYBUF failed: " + errno_text(errno));
    }
    void* p = mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, buf.m.offset);
    if (p == MAP_FAILED) throw IoError("v4l2 device '" + dev + "': mmap of a buffer failed: " + errno_text(errno));
    buffers_.push_back({p, buf.length});
    if (xioctl(fd_, VIDIOC_QBUF, &buf) != 0) {
      throw IoError("v4l2 device '" + dev + "': VIDIOC_QBUF failed: " + errno_text(errno));
    }
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(fd_, VIDIOC_STREAMON, &type) != 0) {
    throw IoError("v4l2 device '" + dev + "': VIDIOC_STREAMON failed: " + errno_text(errno));
  }
  streaming_ = true;
}

void V4l2Source::close() {
  if (fd_ < 0) return;
  if (streaming_) {
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    xioctl(fd_, VIDIOC_STREAMOFF, &type);  // fails harmlessly when the device is already gone
    streaming_ = false;
  }
  for (const auto& b : buffers_) munmap(b.data, b.length);
  buffers_.clear();
  v4l2_requestbuffers req{};
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  xioctl(fd_, VIDIOC_REQBUFS, &req);
  ::close(fd_);
  fd_ = -1;
}

CaptureSource::Result V4l2Source::next(std::chrono::milliseconds timeout) {
  if (fd_ < 0 || !streaming_) lost("not streaming");
  const auto frame_deadline = last_frame_ + std::chrono::milliseconds(settings_.frame_timeout_ms);
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(frame_deadline - std::chrono::steady_clock::now());
  const auto wait = std::clamp(left + std::chrono::milliseconds(1), std::chrono::milliseconds(0), timeout);
  std::array<pollfd, 2> fds{{{fd_, POLLIN, 0}, {wake_fd_, POLLIN, 0}}};
  const int n = ::poll(fds.data(), fds.size(), static_cast<int>(wait.count()));
  if (n < 0) {
    if (errno == EINTR) return {Status::kTimeout, {}};
    lost("poll failed: " + errno_text(errno));
  }
  if (fds[1].revents & POLLIN) {
    std::uint64_t v;
    [[maybe_unused]] const auto r = ::read(wake_fd_, &v, sizeof v);
    return {Status::kTimeout, {}};
  }
  if (n == 0) {
    // Only a wait that found nothing counts: frames queued while nobody asked are not a timeout.
    if (std::chrono::steady_clock::now() >= frame_deadline) {
      lost("no frame for " + std::to_string(settings_.frame_timeout_ms) + " ms");
    }
    return {Status::kTimeout, {}};
  }
  if (fds[0].revents & (POLLERR | POLLHUP | POLLNVAL)) lost("the driver reports an error (unplugged?)");

  v4l2_buffer buf{};
  buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  buf.memory = V4L2_MEMORY_MMAP;
  if (xioctl(fd_, VIDIOC_DQBUF, &buf) != 0) {
    if (errno == EAGAIN) return {Status::kTimeout, {}};
    lost("VIDIOC_DQBUF: " + errno_text(errno));
  }
  Result r;
  const bool usable = !(buf.flags & V4L2_BUF_FLAG_ERROR) && buf.index < buffers_.size() && buf.bytesused > 0;
  if (usable) {
    const auto* data = static_cast<const std::uint8_t*>(buffers_[buf.index].data);
    const std::size_t used = std::min<std::size_t>(buf.bytesused, buffers_[buf.index].length);
    RawImage raw;
    raw.format = pixel_format_;
    raw.width = format_.width;
    raw.height = format_.height;
    raw.bytes.assign(data, data + used);
    raw.planes.push_back({0, stride_, used});
    r.status = Status::kFrame;
    r.frame.timestamp = wall_clock_stamp(buf);
    r.frame.captured_at = std::chrono::steady_clock::now();
    r.frame.sequence = buf.sequence;
    r.frame.raw = std::move(raw);
    last_frame_ = r.frame.captured_at;
  }
  if (xioctl(fd_, VIDIOC_QBUF, &buf) != 0) lost("VIDIOC_QBUF: " + errno_text(errno));
  if (!usable) log().debug("v4l2 {}: the driver flagged a corrupt frame; skipped", settings_.device);
  return r;
}

}  // namespace qdslam::server
