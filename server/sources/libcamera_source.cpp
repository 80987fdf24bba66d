// LibcameraSource (see libcamera_source.hpp).
#include "server/sources/libcamera_source.hpp"

#include <libcamera/libcamera.h>
#include <sys/mman.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <map>
#include <mutex>

#include "core/base/lane.hpp"
#include "core/base/log.hpp"

namespace qdslam::server {
namespace lc = libcamera;
namespace {

struct FormatPair {
  PixelFormat ours;
  lc::PixelFormat theirs;
};
// libcamera names RGB formats after DRM (component order of a little-endian word), so its RGB888
// is B, G, R in memory: our bgr24.
const std::array<FormatPair, 8> kFormatPairs{{{PixelFormat::kYuyv, lc::formats::YUYV},
                                              {PixelFormat::kNv12, lc::formats::NV12},
                                              {PixelFormat::kUyvy, lc::formats::UYVY},
                                              {PixelFormat::kBgr24, lc::formats::RGB888},
                                              {PixelFormat::kRgb24, lc::formats::BGR888},
                                              {PixelFormat::kBgrx32, lc::formats::XRGB8888},
                                              {PixelFormat::kMjpeg, lc::formats::MJPEG},
                                              {PixelFormat::kGray8, lc::formats::R8}}};

std::optional<PixelFormat> ours(const lc::PixelFormat& f) {
  for (const auto& p : kFormatPairs)
    if (p.theirs == f) return p.ours;
  return std::nullopt;
}
lc::PixelFormat theirs(PixelFormat f) {
  for (const auto& p : kFormatPairs)
    if (p.ours == f) return p.theirs;
  return {};
}

double seconds(const timespec& ts) { return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec); }

// Buffer timestamps are CLOCK_MONOTONIC (ns); subscribers want wall-clock stamps.
double wall_clock_stamp(std::uint64_t monotonic_ns) {
  timespec now_real{}, now_mono{};
  clock_gettime(CLOCK_REALTIME, &now_real);
  clock_gettime(CLOCK_MONOTONIC, &now_mono);
  if (monotonic_ns == 0) return seconds(now_real);
  return seconds(now_real) - (seconds(now_mono) - 1e-9 * static_cast<double>(monotonic_ns));
}

// libcamera allows one CameraManager per process at a time: every source shares this one.
std::shared_ptr<lc::CameraManager> shared_manager() {
  static std::mutex mutex;
  static std::weak_ptr<lc::CameraManager> weak;
  std::lock_guard lock(mutex);
  if (auto m = weak.lock()) return m;
  quiet_libcamera_logging();
  std::shared_ptr<lc::CameraManager> m(new lc::CameraManager, [](lc::CameraManager* cm) {
    cm->stop();
    delete cm;
  });
  if (const int r = m->start(); r != 0) {
    throw IoError(std::string("libcamera: CameraManager::start failed: ") + std::strerror(-r));
  }
  weak = m;
  return m;
}

std::string id_list(const std::vector<std::shared_ptr<lc::Camera>>& cams) {
  std::string s;
  for (const auto& c : cams) s += (s.empty() ? "" : ", ") + c->id();
  return s;
}

}  // namespace

void quiet_libcamera_logging() {
  if (!std::getenv("LIBCAMERA_LOG_LEVELS")) setenv("LIBCAMERA_LOG_LEVELS", "*:ERROR", 0);
}

std::vector<std::string> libcamera_camera_ids() {
  auto m = shared_manager();
  std::vector<std::string> ids;
  for (const auto& c : m->cameras()) ids.push_back(c->id());
  return ids;
}

struct LibcameraSource::Impl {
  LibcameraSettings s;
  std::shared_ptr<lc::CameraManager> manager;
  std::shared_ptr<lc::Camera> camera;
  bool acquired = false, started = false;
  std::unique_ptr<lc::CameraConfiguration> config;
  lc::Stream* stream = nullptr;
  std::unique_ptr<lc::FrameBufferAllocator> allocator;
  std::vector<std::unique_ptr<lc::Request>> requests;
  struct Mapping {
    void* data = nullptr;
    std::size_t length = 0;
  };
  std::map<int, Mapping> mappings;  // dmabuf fd -> its mapping (planes of a buffer may share one fd)
  PixelFormat pixel_format = PixelFormat::kYuyv;
  std::size_t stride = 0;
  SourceFormat format;

  // Held for the whole of a requestCompleted callback (libcamera's thread): shutdown() takes it
  // to know that no callback still touches the buffers it is about to free.
  std::mutex callback_mutex;
  bool stopping = false;  // guarded by callback_mutex

  // Frames from libcamera's thread to the capture thread, which normally takes each at once; if it
  // does not, the newest two are kept. Its wait also ends for a disconnect or an interrupt (wake()).
  Lane<CapturedFrame> ready{LanePolicy::kDropOldest, 2};
  std::atomic<bool> lost{false}, interrupted{false};
  std::mutex mutex;  // guards the fields below
  std::uint64_t sequence = 0;
  std::chrono::steady_clock::time_point last_frame;

  std::string name() const {
    return camera ? camera->id() : (s.camera_id.empty() ? "#" + std::to_string(s.camera_index) : s.camera_id);
  }
  void choose_camera();
  void configure();
  void map_buffers();
  void on_request(lc::Request* request);
  void on_disconnect() {
    lost = true;
    ready.wake();
  }
  void shutdown();
};

void LibcameraSource::Impl::choose_camera() {
  const auto cams = manager->cameras();
  if (cams.empty()) {
    throw IoError(
        "libcamera found no camera (CameraManager lists 0 cameras): is the sensor connected, its driver "
        "loaded and the libcamera pipeline handler / IPA for it installed?");
  }
  if (!s.camera_id.empty()) {
    camera = manager->get(s.camera_id);
    if (!camera) {
      throw IoError("libcamera camera '" + s.camera_id + "' not found; cameras: " + id_list(cams) +
                    " (config key source.camera_id)");
    }
  } else {
    if (s.camera_index >= static_cast<int>(cams.size())) {
      throw IoError("libcamera camera index " + std::to_string(s.camera_index) + " is out of range: " +
                    std::to_string(cams.size()) + " camera(s): " + id_list(cams) + " (config key source.camera_index)");
    }
    camera = cams[static_cast<std::size_t>(s.camera_index)];
  }
}

void LibcameraSource::Impl::configure() {
  const lc::StreamRole role =
      s.stream_role == "viewfinder" ? lc::StreamRole::Viewfinder : lc::StreamRole::VideoRecording;
  config = camera->generateConfiguration({role});
  if (!config || config->empty())
    throw IoError("libcamera camera '" + name() + "' has no stream for the role " + s.stream_role);
  lc::StreamConfiguration& sc = config->at(0);
  sc.size = lc::Size(static_cast<unsigned>(s.width), static_cast<unsigned>(s.height));
  std::optional<PixelFormat> want;
  if (s.pixel_format != "auto") {
    want = parse_pixel_format(s.pixel_format);
    if (!want) {
      throw ConfigError("config key 'source.pixel_format': value '" + s.pixel_format + "' is not one of {auto, " +
                        pixel_format_names() + "}");
    }
    sc.pixelFormat = theirs(*want);
  } else if (!ours(sc.pixelFormat)) {
    for (const auto& p : kFormatPairs) {
      const auto offered = sc.formats().pixelformats();
      if (std::find(offered.begin(), offered.end(), p.theirs) != offered.end()) {
        sc.pixelFormat = p.theirs;
        break;
      }
    }
  }
  const auto status = config->validate();
  if (status == lc::CameraConfiguration::Invalid) {
    throw IoError("libcamera camera '" + name() + "' rejects the stream configuration " + sc.toString());
  }
  const auto got = ours(sc.pixelFormat);
  if (!got || (want && *got != *want)) {
    std::string offered;
    for (const auto& f : sc.formats().pixelformats()) offered += (offered.empty() ? "" : ", ") + f.toString();
    throw ConfigError("config key 'source.pixel_format': value '" + s.pixel_format + "': camera '" + name() +
                      "' streams " + sc.pixelFormat.toString() + " (it offers: " + offered + "; qdslam converts " +
                      pixel_format_names() + ")");
  }
  if (status == lc::CameraConfiguration::Adjusted)
    log().warn("libcamera {}: configuration adjusted to {}", name(), sc.toString());
  if (const int r = camera->configure(config.get()); r != 0) {
    throw IoError("libcamera camera '" + name() + "': configure(" + sc.toString() + ") failed: " + std::strerror(-r));
  }
  stream = sc.stream();
  pixel_format = *got;
  stride = sc.stride ? sc.stride : min_stride(pixel_format, static_cast<int>(sc.size.width));
  format = {static_cast<int>(sc.size.width), static_cast<int>(sc.size.height), to_string(pixel_format), s.fps};
}

void LibcameraSource::Impl::map_buffers() {
  allocator = std::make_unique<lc::FrameBufferAllocator>(camera);
  if (allocator->allocate(stream) < 0) throw IoError("libcamera camera '" + name() + "': buffer allocation failed");
  for (const auto& buffer : allocator->buffers(stream)) {
    std::map<int, std::size_t> extent;
    for (const auto& plane : buffer->planes()) {
      const std::size_t end =
          (plane.offset == lc::FrameBuffer::Plane::kInvalidOffset ? 0 : plane.offset) + plane.length;
      extent[plane.fd.get()] = std::max(extent[plane.fd.get()], end);
    }
    for (const auto& [fd, length] : extent) {
      if (mappings.count(fd)) continue;
      void* p = mmap(nullptr, length, PROT_READ, MAP_SHARED, fd, 0);
      if (p == MAP_FAILED)
        throw IoError("libcamera camera '" + name() + "': mmap of a buffer failed: " + std::strerror(errno));
      mappings[fd] = {p, length};
    }
    std::unique_ptr<lc::Request> request = camera->createRequest();
    if (!request || request->addBuffer(stream, buffer.get()) != 0) {
      throw IoError("libcamera camera '" + name() + "': cannot create a capture request");
    }
    requests.push_back(std::move(request));
  }
}

void LibcameraSource::Impl::on_request(lc::Request* request) {
  std::lock_guard callback_lock(callback_mutex);
  if (stopping || request->status() == lc::Request::RequestCancelled) return;
  const lc::FrameBuffer* fb = request->findBuffer(stream);
  std::optional<CapturedFrame> frame;
  if (fb && fb->metadata().status == lc::FrameMetadata::FrameSuccess) {
    RawImage raw;
    raw.format = pixel_format;
    raw.width = format.width;
    raw.height = format.height;
    const auto& planes = fb->planes();
    const auto used = fb->metadata().planes();
    for (std::size_t i = 0; i < planes.size(); ++i) {
      const auto it = mappings.find(planes[i].fd.get());
      if (it == mappings.end()) continue;
      const std::size_t offset = planes[i].offset == lc::FrameBuffer::Plane::kInvalidOffset ? 0 : planes[i].offset;
      const std::size_t n =
          std::min<std::size_t>(i < used.size() ? used[i].bytesused : planes[i].length, planes[i].length);
      if (offset + n > it->second.length) continue;
      const auto* src = static_cast<const std::uint8_t*>(it->second.data) + offset;
      raw.planes.push_back({raw.bytes.size(), stride, n});
      raw.bytes.insert(raw.bytes.end(), src, src + n);
    }
    CapturedFrame f;
    f.timestamp = wall_clock_stamp(fb->metadata().timestamp);
    f.captured_at = std::chrono::steady_clock::now();
    f.raw = std::move(raw);
    frame = std::move(f);
  }
  // Back to the camera at once: the copy above is all we keep of the buffer.
  request->reuse(lc::Request::ReuseBuffers);
  camera->queueRequest(request);
  if (!frame) return;
  {
    std::lock_guard lock(mutex);
    frame->sequence = sequence++;
    last_frame = std::chrono::steady_clock::now();
  }
  ready.push(std::move(*frame));
}

void LibcameraSource::Impl::shutdown() {
  {
    std::lock_guard callback_lock(callback_mutex);
    stopping = true;
  }
  if (camera) {
    camera->requestCompleted.disconnect(this);
    camera->disconnected.disconnect(this);
    if (started) camera->stop();
  }
  started = false;
  requests.clear();
  if (allocator && stream) allocator->free(stream);
  allocator.reset();
  for (const auto& [fd, m] : mappings) munmap(m.data, m.length);
  mappings.clear();
  if (camera && acquired) camera->release();
  acquired = false;
  config.reset();
  camera.reset();
  stream = nullptr;
  ready.clear();
  lost = false;
}

LibcameraSource::LibcameraSource(LibcameraSettings settings) : impl_(std::make_unique<Impl>()) {
  impl_->s = std::move(settings);
}

LibcameraSource::~LibcameraSource() { close(); }

void LibcameraSource::open() {
  Impl& d = *impl_;
  close();
  if (!d.manager) d.manager = shared_manager();
  try {
    d.choose_camera();
    if (d.camera->acquire() != 0) throw IoError("libcamera camera '" + d.name() + "' is in use by another process");
    d.acquired = true;
    d.configure();
    d.map_buffers();
    {
      std::lock_guard callback_lock(d.callback_mutex);
      d.stopping = false;
    }
    d.lost = false;
    {
      std::lock_guard lock(d.mutex);
      d.last_frame = std::chrono::steady_clock::now();
    }
    d.camera->requestCompleted.connect(&d, &Impl::on_request);
    d.camera->disconnected.connect(&d, &Impl::on_disconnect);
    lc::ControlList controls(d.camera->controls());
    if (d.s.fps > 0 && d.camera->controls().count(lc::controls::FrameDurationLimits.id())) {
      const auto us = static_cast<std::int64_t>(1e6 / d.s.fps);
      controls.set(lc::controls::FrameDurationLimits, lc::Span<const std::int64_t, 2>({us, us}));
    }
    if (const int r = d.camera->start(&controls); r != 0) {
      throw IoError("libcamera camera '" + d.name() + "': start failed: " + std::strerror(-r));
    }
    d.started = true;
    for (auto& req : d.requests) {
      if (d.camera->queueRequest(req.get()) != 0)
        throw IoError("libcamera camera '" + d.name() + "': queueRequest failed");
    }
  } catch (...) {
    d.shutdown();
    throw;
  }
  log().info("libcamera: {} streaming", description());
}

void LibcameraSource::close() {
  if (impl_->camera) impl_->shutdown();
}

void LibcameraSource::interrupt() {
  impl_->interrupted = true;
  impl_->ready.wake();
}

std::string LibcameraSource::description() const {
  const Impl& d = *impl_;
  std::string s = "libcamera " + d.name();
  if (d.format.width)
    s += " " + std::to_string(d.format.width) + "x" + std::to_string(d.format.height) + " " + d.format.pixel_format;
  return s;
}

SourceFormat LibcameraSource::format() const { return impl_->format; }

CaptureSource::Result LibcameraSource::next(std::chrono::milliseconds timeout) {
  Impl& d = *impl_;
  if (!d.started) throw DeviceLostError("libcamera camera '" + d.name() + "' is not streaming");
  std::chrono::steady_clock::time_point frame_deadline;
  {
    std::lock_guard lock(d.mutex);
    frame_deadline = d.last_frame + std::chrono::milliseconds(d.s.frame_timeout_ms);
  }
  const auto deadline = std::min(std::chrono::steady_clock::now() + timeout, frame_deadline);
  std::optional<CapturedFrame> frame = d.ready.pop_until(deadline);
  if (d.lost) throw DeviceLostError("libcamera camera '" + d.name() + "' disconnected");
  if (frame) return {Status::kFrame, std::move(*frame)};
  if (d.interrupted.exchange(false)) return {Status::kTimeout, {}};
  if (std::chrono::steady_clock::now() >= frame_deadline) {
    throw DeviceLostError("libcamera camera '" + d.name() + "' lost: no frame for " +
                          std::to_string(d.s.frame_timeout_ms) + " ms");
  }
  return {Status::kTimeout, {}};
}

}  // namespace qdslam::server
