// Map file writing and reading (the format is documented in map_file.hpp).
#include "core/map/map_file.hpp"

#include <tbb/parallel_for.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <type_traits>

#include "core/base/crc32.hpp"
#include "core/base/error.hpp"

namespace qdslam {
namespace {

constexpr std::array<char, 8> kMagic{'Q', 'D', 'S', 'L', 'A', 'M', 'M', 'P'};
constexpr std::size_t kPreambleBytes = 16;           // magic, version, header length
constexpr std::uint32_t kMaxHeaderBytes = 1u << 20;  // far above any real header
constexpr int kGridCellPx = 16;

constexpr std::uint32_t fourcc(const char (&s)[5]) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = v << 8 | static_cast<unsigned char>(s[i]);
  return v;
}
constexpr std::array<std::uint32_t, 3> kSectionTags{fourcc("KFRM"), fourcc("LMRK"), fourcc("END ")};
constexpr std::array<const char*, 3> kSectionNames{"KFRM section", "LMRK section", "END section"};

enum class MatEncoding : std::uint8_t { kAbsent = 0, kPng = 1, kRaw = 2 };

[[noreturn]] void fail(const std::string& source, const std::string& problem) {
  throw IoError("map file '" + source + "': " + problem);
}

std::string hex32(std::uint32_t v) {
  std::array<char, 11> s{};
  std::snprintf(s.data(), s.size(), "0x%08x", v);
  return s.data();
}

// Copies `bytes` bytes of `unit`-byte numbers between host order and little-endian (symmetric).
void copy_le(std::uint8_t* dst, const std::uint8_t* src, std::size_t bytes, std::size_t unit) {
  if (std::endian::native == std::endian::little || unit == 1) {
    std::memcpy(dst, src, bytes);
    return;
  }
  for (std::size_t at = 0; at + unit <= bytes; at += unit)
    for (std::size_t b = 0; b < unit; ++b) dst[at + b] = src[at + unit - 1 - b];
}

// On-disk widths follow the host types below (int = i32, std::size_t = u64), checked here.
static_assert(sizeof(int) == 4 && sizeof(std::size_t) == 8 && sizeof(float) == 4 && sizeof(double) == 8);

template <class T>
using UintOf =
    std::conditional_t<sizeof(T) == 1, std::uint8_t, std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>;

using Bytes = std::vector<std::uint8_t>;

class ByteWriter {
 public:
  explicit ByteWriter(std::size_t reserve = 0) { buf_.reserve(reserve); }
  Bytes take() { return std::move(buf_); }

  template <class... T>
  void put(T... v) {
    (put_one(v), ...);
  }
  void put_bytes(const void* data, std::size_t n, std::size_t unit = 1) {
    if (n) copy_le(grow(n), static_cast<const std::uint8_t*>(data), n, unit);
  }
  // A u32 count followed by that many items (numbers, or structs of `unit`-byte numbers).
  template <class T>
  void put_array(const T* data, std::size_t n, std::size_t unit) {
    put(static_cast<std::uint32_t>(n));
    put_bytes(data, n * sizeof(T), unit);
  }

 private:
  std::uint8_t* grow(std::size_t n) {
    const std::size_t at = buf_.size();
    buf_.resize(at + n);
    return buf_.data() + at;
  }
  template <class T>
  void put_one(T v) {
    static_assert(std::is_arithmetic_v<T> && sizeof(UintOf<T>) == sizeof(T));
    const auto u = std::bit_cast<UintOf<T>>(v);
    std::uint8_t* p = grow(sizeof(T));
    for (std::size_t i = 0; i < sizeof(T); ++i) p[i] = static_cast<std::uint8_t>(u >> (8 * i));
  }
  Bytes buf_;
};

// Every read is bounds-checked: running past the end throws a "truncated" IoError, never UB.
// The error context (section, item i of n) is kept as parts and formatted only on failure.
class ByteReader {
 public:
  ByteReader(std::span<const std::uint8_t> data, const std::string& source, const char* section)
      : data_(data), source_(source), section_(section) {}
  void set_section(const char* section) { section_ = section; }
  void set_item(const char* kind, std::size_t index, std::size_t count) {
    item_ = kind;
    index_ = index;
    count_ = count;
  }
  std::size_t remaining() const { return data_.size() - pos_; }
  std::size_t offset() const { return pos_; }
  std::string where() const {
    std::string s = std::string("in the ") + section_;
    if (item_)
      s += std::string(" (") + item_ + " " + std::to_string(index_ + 1) + " of " + std::to_string(count_) + ")";
    return s;
  }
  [[noreturn]] void corrupt(const std::string& problem) const { fail(source_, problem + " " + where()); }
  [[noreturn]] void truncated(const std::string& detail) const {
    fail(source_, "truncated " + where() + " (" + detail + " at offset " + std::to_string(pos_) + ", " +
                      std::to_string(remaining()) + " bytes left)");
  }

  std::span<const std::uint8_t> take(std::uint64_t n) {
    if (n > remaining()) truncated(std::to_string(n) + " bytes needed");
    const auto out = data_.subspan(pos_, static_cast<std::size_t>(n));
    pos_ += static_cast<std::size_t>(n);
    return out;
  }
  template <class T>
  T get() {
    const auto p = take(sizeof(T));
    UintOf<T> u = 0;
    for (std::size_t i = 0; i < sizeof(T); ++i) u = static_cast<UintOf<T>>(u | static_cast<UintOf<T>>(p[i]) << (8 * i));
    return std::bit_cast<T>(u);
  }
  template <class... T>
  void get_into(T&... v) {
    ((v = get<T>()), ...);
  }
  // A count of items of at least `item_bytes` each, rejected before anything is allocated for it
  // when the remaining bytes cannot hold that many.
  template <class T>
  std::size_t get_count(std::size_t item_bytes) {
    const std::uint64_t n = get<T>();
    if (item_bytes && n > remaining() / item_bytes)
      truncated(std::to_string(n) + " items of " + std::to_string(item_bytes) + " bytes announced");
    return static_cast<std::size_t>(n);
  }
  std::string get_str() {
    const auto b = take(get<std::uint32_t>());
    return {reinterpret_cast<const char*>(b.data()), b.size()};
  }
  void get_bytes(void* dst, std::size_t n, std::size_t unit = 1) {
    if (n) copy_le(static_cast<std::uint8_t*>(dst), take(n).data(), n, unit);
  }
  // A u32 count followed by that many numbers, into `v`.
  template <class T>
  void get_array(std::vector<T>& v, std::size_t unit) {
    v.resize(get_count<std::uint32_t>(sizeof(T)));
    get_bytes(v.data(), v.size() * sizeof(T), unit);
  }

 private:
  std::span<const std::uint8_t> data_;
  std::size_t pos_ = 0;
  const std::string& source_;
  const char* section_;
  const char* item_ = nullptr;
  std::size_t index_ = 0, count_ = 0;
};

// What is wrong with a frame's per-keypoint arrays (empty when they agree); checked on save and load.
std::string frame_problem(const FrameData& f, std::size_t landmark_slots) {
  const std::size_t n = f.keypoints.size();
  auto sizes = [&](const char* what, std::size_t m) {
    return std::to_string(n) + " keypoints but " + std::to_string(m) + " " + what;
  };
  if (static_cast<std::size_t>(f.descriptors.rows) != n) return sizes("descriptor rows", f.descriptors.size().height);
  if (!f.descriptors.empty() && (f.descriptors.type() != CV_8UC1 || f.descriptors.cols != 32))
    return "descriptors are not N x 32 CV_8U";
  if (f.normalized.size() != n) return sizes("normalized points", f.normalized.size());
  if (landmark_slots != n) return sizes("landmark slots", landmark_slots);
  if (!f.keypoint_colors.empty() && f.keypoint_colors.size() != n)
    return sizes("keypoint colours", f.keypoint_colors.size());
  for (std::size_t i = 0; i < n; ++i) {
    const int o = f.keypoints[i].octave;
    if (o < 0 || static_cast<std::size_t>(o) >= f.level_scales.size())
      return "keypoint " + std::to_string(i) + " has octave " + std::to_string(o) + " but there are " +
             std::to_string(f.level_scales.size()) + " level scales";
  }
  return {};
}

bool png_encodable(const cv::Mat& m) {
  const int c = m.channels();
  return m.dims == 2 && !m.empty() && (m.depth() == CV_8U || m.depth() == CV_16U) && (c == 1 || c == 3 || c == 4);
}

// `png`: compress losslessly as PNG (falls back to raw if the codec refuses).
void put_mat(ByteWriter& w, const cv::Mat& m, bool png, const char* what) {
  if (m.empty()) {
    w.put(static_cast<std::uint8_t>(MatEncoding::kAbsent));
    return;
  }
  if (m.dims != 2) throw InputError(std::string(what) + " has " + std::to_string(m.dims) + " dimensions");
  std::vector<std::uint8_t> encoded;
  // OpenCV's default PNG settings (one filter, fastest deflate, RLE) are its tuned-for-speed path:
  // about twice as fast as explicit compression levels, for the same size on endoscope images.
  png = png && png_encodable(m) && cv::imencode(".png", m, encoded);
  w.put(static_cast<std::uint8_t>(png ? MatEncoding::kPng : MatEncoding::kRaw), m.type(), m.rows, m.cols);
  if (png) {
    w.put(static_cast<std::uint64_t>(encoded.size()));
    w.put_bytes(encoded.data(), encoded.size());
    return;
  }
  const std::size_t row_bytes = static_cast<std::size_t>(m.cols) * m.elemSize();
  for (int r = 0; r < m.rows; ++r) w.put_bytes(m.ptr(r), row_bytes, m.elemSize1());
}

// A PNG waiting to be decoded into a FrameData image (decoding runs in parallel after parsing).
struct PendingPng {
  std::span<const std::uint8_t> data;
  cv::Mat* dst = nullptr;
  int type = 0, rows = 0, cols = 0;
  std::string what;
};

void get_mat(ByteReader& r, cv::Mat& dst, std::vector<PendingPng>* pngs, const char* what) {
  const auto enc = r.get<std::uint8_t>();
  if (enc == static_cast<std::uint8_t>(MatEncoding::kAbsent)) return;
  const bool png = enc == static_cast<std::uint8_t>(MatEncoding::kPng);
  if (!png && enc != static_cast<std::uint8_t>(MatEncoding::kRaw))
    r.corrupt("corrupt: " + std::string(what) + " has unknown encoding " + std::to_string(enc));
  const auto type = r.get<std::int32_t>(), rows = r.get<std::int32_t>(), cols = r.get<std::int32_t>();
  if (type < 0 || type > CV_MAT_TYPE_MASK || rows <= 0 || cols <= 0)
    r.corrupt("corrupt: " + std::string(what) + " has type " + std::to_string(type) + " and size " +
              std::to_string(cols) + "x" + std::to_string(rows));
  if (png) {
    const auto n = r.get<std::uint64_t>();
    if (!pngs || n > static_cast<std::uint64_t>(INT_MAX)) r.corrupt("corrupt: " + std::string(what) + " as PNG");
    pngs->push_back({r.take(n), &dst, type, rows, cols, std::string(what) + " " + r.where()});
    return;
  }
  const std::size_t row_bytes = static_cast<std::size_t>(cols) * static_cast<std::size_t>(CV_ELEM_SIZE(type));
  if (static_cast<std::uint64_t>(rows) > r.remaining() / row_bytes)
    r.truncated(std::string(what) + " of " + std::to_string(rows) + " rows of " + std::to_string(row_bytes) + " bytes");
  dst.create(rows, cols, type);
  for (int y = 0; y < rows; ++y) r.get_bytes(dst.ptr(y), row_bytes, static_cast<std::size_t>(CV_ELEM_SIZE1(type)));
}

// Decodes every pending PNG (in parallel) into its image and checks the stored type and size.
void decode_pngs(std::vector<PendingPng>& pngs, const std::string& source) {
  std::vector<std::string> errors(pngs.size());
  tbb::parallel_for(std::size_t{0}, pngs.size(), [&](std::size_t i) {
    PendingPng& p = pngs[i];
    std::string& error = errors[i];
    try {
      *p.dst = cv::imdecode(cv::_InputArray(p.data.data(), static_cast<int>(p.data.size())), cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception& e) {
      error = e.what();
    }
    if (error.empty() && (p.dst->type() != p.type || p.dst->rows != p.rows || p.dst->cols != p.cols))
      error = p.dst->empty() ? "not a readable PNG" : "decodes to another type or size";
  });
  for (std::size_t k = 0; k < pngs.size(); ++k)
    if (!errors[k].empty()) fail(source, "corrupt " + pngs[k].what + ": " + errors[k]);
}

void put_pose(ByteWriter& w, const SE3d& T) {
  const Eigen::Quaterniond q(T.rotation());
  const Eigen::Vector3d& t = T.translation();
  w.put(t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
}

SE3d get_pose(ByteReader& r) {
  std::array<double, 7> v;
  for (double& x : v) x = r.get<double>();
  const Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
  if (!std::isfinite(v[0] + v[1] + v[2]) || !(std::abs(q.norm() - 1.0) < 1e-6)) r.corrupt("corrupt: invalid pose");
  SE3d T = SE3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = Eigen::Vector3d(v[0], v[1], v[2]);
  return T;
}

Bytes encode_keyframe(const Keyframe& kf, std::uint32_t version) {
  const FrameData* f = kf.frame.get();
  // PNGs are smaller than the raw images, so this reserves enough for the whole keyframe.
  ByteWriter w(256 + (f ? f->size() * 84 + (f->gray.total() * f->gray.elemSize()) +
                              f->valid_mask.total() * f->valid_mask.elemSize() + f->color.total() * f->color.elemSize()
                        : 0));
  w.put(kf.id, kf.parent);
  put_pose(w, kf.T_w_c);
  w.put(static_cast<std::uint8_t>(f ? 1 : 0));
  if (f) {
    w.put(f->frame_index, f->timestamp, f->width, f->height);
    w.put_array(f->level_scales.data(), f->level_scales.size(), sizeof(double));
    w.put(static_cast<std::uint32_t>(f->size()));
    for (const cv::KeyPoint& kp : f->keypoints)
      w.put(kp.pt.x, kp.pt.y, kp.size, kp.angle, kp.response, kp.octave, kp.class_id);
    put_mat(w, f->descriptors, false, "descriptors");
    static_assert(sizeof(Eigen::Vector2d) == 2 * sizeof(double));
    w.put_array(f->normalized.data(), f->normalized.size(), sizeof(double));
    put_mat(w, f->gray, true, "gray image");
    put_mat(w, f->valid_mask, true, "valid mask");
    put_mat(w, f->color, true, "colour image");
    put_mat(w, f->thumbnail, false, "thumbnail");
    static_assert(sizeof(cv::Vec3b) == 3);
    if (version >= 2) w.put_array(f->keypoint_colors.data(), f->keypoint_colors.size(), 1);
    if (version >= 3) put_mat(w, f->instrument_mask, true, "instrument mask");
  }
  w.put_array(kf.landmarks.data(), kf.landmarks.size(), sizeof(LandmarkId));
  return w.take();
}

// The KFRM payload as chunks (a count, then one per keyframe), encoded in parallel: PNG
// compression is most of the saving time.
std::vector<Bytes> encode_keyframes(const Map& map, const std::string& source, std::uint32_t version) {
  std::vector<const Keyframe*> kfs;
  for (const auto& [id, kf] : map.keyframes()) {
    const std::string problem = kf.frame ? frame_problem(*kf.frame, kf.landmarks.size()) : std::string();
    if (!problem.empty()) fail(source, "cannot save keyframe " + std::to_string(id) + ": " + problem);
    kfs.push_back(&kf);
  }
  std::vector<Bytes> chunks(kfs.size() + 1);
  std::vector<std::string> errors(kfs.size());
  // TBB, like every other parallel loop of ours (OpenCV's own thread pool synchronises in ways
  // ThreadSanitizer cannot see, so it reports every save as racing with the map's destruction).
  tbb::parallel_for(std::size_t{0}, kfs.size(), [&](std::size_t k) {
    try {
      chunks[k + 1] = encode_keyframe(*kfs[k], version);
    } catch (const std::exception& e) {
      errors[k] = e.what();
    }
  });
  for (std::size_t k = 0; k < kfs.size(); ++k)
    if (!errors[k].empty()) fail(source, "cannot save keyframe " + std::to_string(kfs[k]->id) + ": " + errors[k]);
  ByteWriter count;
  count.put(static_cast<std::uint64_t>(kfs.size()));
  chunks[0] = count.take();
  return chunks;
}

Bytes encode_landmarks(const Map& map) {
  std::vector<const Landmark*> lms;
  lms.reserve(map.landmark_count());
  for (const auto& [id, lm] : map.landmarks()) lms.push_back(&lm);
  // By id, so that saving the same map twice gives the same bytes.
  std::sort(lms.begin(), lms.end(), [](const Landmark* a, const Landmark* b) { return a->id < b->id; });
  ByteWriter w(16 + lms.size() * 180);
  w.put(static_cast<std::uint64_t>(lms.size()));
  for (const Landmark* lm : lms) {
    w.put(lm->id, lm->p_w.x(), lm->p_w.y(), lm->p_w.z());
    put_mat(w, lm->descriptor, false, "landmark descriptor");
    w.put(static_cast<std::uint32_t>(lm->observations.size()));
    for (const auto& [kf, kp] : lm->observations) w.put(kf, kp);
    w.put(lm->reference, lm->normal.x(), lm->normal.y(), lm->normal.z(), lm->min_distance, lm->max_distance,
          lm->visible, lm->found, lm->created_at_keyframe);
  }
  return w.take();
}

// The whole file as a list of byte chunks, so that saving writes it without one more copy.
std::vector<Bytes> encode_chunks(const Map& map, const CameraIntrinsics& camera, const std::string& created_by,
                                 const std::string& source, std::uint32_t version) {
  ByteWriter header;
  const auto& d = camera.dist;
  header.put(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, d[0], d[1], d[2], d[3], d[4]);
  header.put(map.keyframe_count(), map.landmark_count(), map.next_keyframe_id(), map.next_landmark_id());
  header.put_array(created_by.data(), created_by.size(), 1);
  const Bytes h = header.take();
  ByteWriter pre;
  pre.put_bytes(kMagic.data(), kMagic.size());
  pre.put(version, static_cast<std::uint32_t>(h.size()));
  pre.put_bytes(h.data(), h.size());
  pre.put(crc32(h));

  std::vector<Bytes> out;
  out.push_back(pre.take());
  std::vector<Bytes> landmarks;
  landmarks.push_back(encode_landmarks(map));
  std::array<std::vector<Bytes>, 3> payloads{encode_keyframes(map, source, version), std::move(landmarks), {}};
  for (std::size_t s = 0; s < payloads.size(); ++s) {
    std::uint64_t length = 0;
    std::uint32_t crc = 0;
    for (const Bytes& c : payloads[s]) {
      length += c.size();
      crc = crc32(c, crc);
    }
    ByteWriter head, tail;
    head.put(kSectionTags[s], length);
    tail.put(crc);
    out.push_back(head.take());
    for (Bytes& c : payloads[s]) out.push_back(std::move(c));
    out.push_back(tail.take());
  }
  return out;
}

// ---- reading ----

MapFileInfo decode_header(ByteReader& r, const std::string& source) {
  const std::size_t have = std::min(r.remaining(), kMagic.size());
  const auto magic = r.take(have);
  if (!std::equal(magic.begin(), magic.end(), kMagic.begin()))
    fail(source, "not a qdslam map (it does not start with \"QDSLAMMP\")");
  r.take(kMagic.size() - have);
  MapFileInfo info;
  info.version = r.get<std::uint32_t>();
  if (info.version < kOldestMapFileVersion || info.version > kMapFileVersion)
    fail(source, "map file version " + std::to_string(info.version) + ", this build reads versions " +
                     std::to_string(kOldestMapFileVersion) + " to " + std::to_string(kMapFileVersion));
  const auto length = r.get<std::uint32_t>();
  if (length > kMaxHeaderBytes) fail(source, "corrupt header (length " + std::to_string(length) + ")");
  r.set_section("header");
  const auto header = r.take(length);
  if (const auto stored = r.get<std::uint32_t>(), actual = crc32(header); stored != actual)
    fail(source, "corrupt header (checksum mismatch: stored " + hex32(stored) + ", computed " + hex32(actual) + ")");
  ByteReader h(header, source, "header");
  CameraIntrinsics& c = info.camera;
  h.get_into(c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4]);
  h.get_into(info.keyframes, info.landmarks, info.next_keyframe_id, info.next_landmark_id);
  info.created_by = h.get_str();
  return info;
}

struct PendingKeyframe {
  KeyframeId id = kNoId, parent = kNoId;
  SE3d T_w_c;
  std::shared_ptr<FrameData> frame;
  std::vector<LandmarkId> landmarks;
};

std::vector<PendingKeyframe> decode_keyframes(ByteReader& r, std::vector<PendingPng>& pngs, std::uint32_t version) {
  const std::size_t n = r.get_count<std::uint64_t>(4 + 4 + 56 + 1 + 4);
  std::vector<PendingKeyframe> out(n);
  for (std::size_t i = 0; i < n; ++i) {
    PendingKeyframe& k = out[i];
    r.set_item("keyframe", i, n);
    r.get_into(k.id, k.parent);
    k.T_w_c = get_pose(r);
    const auto has_frame = r.get<std::uint8_t>();
    if (has_frame > 1) r.corrupt("corrupt: frame flag " + std::to_string(has_frame));
    if (has_frame) {
      auto f = std::make_shared<FrameData>();
      r.get_into(f->frame_index, f->timestamp, f->width, f->height);
      r.get_array(f->level_scales, sizeof(double));
      f->keypoints.resize(r.get_count<std::uint32_t>(28));
      for (cv::KeyPoint& kp : f->keypoints)
        r.get_into(kp.pt.x, kp.pt.y, kp.size, kp.angle, kp.response, kp.octave, kp.class_id);
      get_mat(r, f->descriptors, nullptr, "descriptors");
      r.get_array(f->normalized, sizeof(double));
      get_mat(r, f->gray, &pngs, "gray image");
      get_mat(r, f->valid_mask, &pngs, "valid mask");
      get_mat(r, f->color, &pngs, "colour image");
      get_mat(r, f->thumbnail, nullptr, "thumbnail");
      if (version >= 2) r.get_array(f->keypoint_colors, 1);
      if (version >= 3) get_mat(r, f->instrument_mask, &pngs, "instrument mask");
      k.frame = std::move(f);
    }
    r.get_array(k.landmarks, sizeof(LandmarkId));
    const std::string problem = k.frame               ? frame_problem(*k.frame, k.landmarks.size())
                                : k.landmarks.empty() ? std::string()
                                                      : "landmark slots without a frame";
    if (!problem.empty()) r.corrupt("inconsistent keyframe " + std::to_string(k.id) + ": " + problem);
  }
  if (r.remaining()) r.corrupt("corrupt: " + std::to_string(r.remaining()) + " unparsed bytes");
  return out;
}

// Restores the landmarks and their observations into `map` (whose keyframes are there already).
std::size_t restore_landmarks(ByteReader& r, Map& map) {
  const std::size_t n = r.get_count<std::uint64_t>(4 + 24 + 1 + 4 + 4 + 24 + 16 + 8 + 8);
  std::vector<std::pair<KeyframeId, int>> obs;
  for (std::size_t i = 0; i < n; ++i) {
    r.set_item("landmark", i, n);
    LandmarkId id = 0;
    Eigen::Vector3d p_w;
    r.get_into(id, p_w.x(), p_w.y(), p_w.z());
    if (id == kNoId || map.landmark(id)) r.corrupt("inconsistent ids: landmark id " + std::to_string(id) + " twice");
    Landmark& lm = map.restore_landmark(id, p_w);
    get_mat(r, lm.descriptor, nullptr, "descriptor");
    obs.resize(r.get_count<std::uint32_t>(8));
    for (auto& [kf, kp] : obs) r.get_into(kf, kp);
    r.get_into(lm.reference, lm.normal.x(), lm.normal.y(), lm.normal.z(), lm.min_distance, lm.max_distance, lm.visible,
               lm.found, lm.created_at_keyframe);
    for (const auto& [kf_id, kp] : obs) {
      const Keyframe* kf = map.keyframe(kf_id);
      if (!kf || kp < 0 || static_cast<std::size_t>(kp) >= kf->landmarks.size())
        r.corrupt("inconsistent ids: landmark " + std::to_string(id) + " observed by keyframe " +
                  std::to_string(kf_id) +
                  (kf ? " at keypoint " + std::to_string(kp) + ", out of range," : ", not in the map,"));
      map.add_observation(id, kf_id, kp);
    }
  }
  if (r.remaining()) r.corrupt("corrupt: " + std::to_string(r.remaining()) + " unparsed bytes");
  return n;
}

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

File open_for_reading(const std::string& path) {
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) fail(path, std::string("cannot open (") + std::strerror(errno) + ")");
  return f;
}

// Appends up to `n` bytes from `f` to `buf`; stops early at the end of the file.
void read_some(std::FILE* f, Bytes& buf, std::size_t n, const std::string& path) {
  const std::size_t at = buf.size();
  buf.resize(at + n);
  const std::size_t got = std::fread(buf.data() + at, 1, n, f);
  if (got < n && std::ferror(f)) fail(path, std::string("cannot read (") + std::strerror(errno) + ")");
  buf.resize(at + got);
}

}  // namespace

std::vector<std::uint8_t> encode_map(const Map& map, const CameraIntrinsics& camera, const std::string& created_by,
                                     const std::string& source, std::uint32_t version) {
  if (version < kOldestMapFileVersion || version > kMapFileVersion)
    fail(source, "cannot write map file version " + std::to_string(version));
  std::vector<Bytes> chunks = encode_chunks(map, camera, created_by, source, version);
  std::size_t total = 0;
  for (const Bytes& c : chunks) total += c.size();
  Bytes out;
  out.reserve(total);
  for (const Bytes& c : chunks) out.insert(out.end(), c.begin(), c.end());
  return out;
}

LoadedMap decode_map(std::span<const std::uint8_t> bytes, const std::string& source) {
  ByteReader r(bytes, source, "preamble");
  const MapFileInfo info = decode_header(r, source);

  std::array<std::span<const std::uint8_t>, 3> payloads;
  for (std::size_t s = 0; s < kSectionTags.size(); ++s) {
    const std::string name = kSectionNames[s];
    if (r.remaining() == 0)
      fail(source, "truncated: the file ends after the " + std::string(s ? kSectionNames[s - 1] : "header") + " (" +
                       name + " missing)");
    r.set_section(kSectionNames[s]);
    const std::size_t start = r.offset();
    const auto tag = r.get<std::uint32_t>();
    if (tag != kSectionTags[s])
      fail(source,
           "corrupt: expected the " + name + " at offset " + std::to_string(start) + ", found tag " + hex32(tag));
    const auto length = r.get<std::uint64_t>();
    if (length > r.remaining() || r.remaining() - length < 4)
      r.truncated(std::to_string(length) + " payload bytes and a checksum announced");
    payloads[s] = r.take(length);
    if (const auto stored = r.get<std::uint32_t>(), actual = crc32(payloads[s]); stored != actual)
      fail(source,
           "corrupt " + name + " (checksum mismatch: stored " + hex32(stored) + ", computed " + hex32(actual) + ")");
  }
  if (!payloads[2].empty()) fail(source, "corrupt: the END section is not empty");
  if (r.remaining()) fail(source, "corrupt: " + std::to_string(r.remaining()) + " bytes after the END section");

  std::vector<PendingPng> pngs;
  ByteReader kr(payloads[0], source, kSectionNames[0]);
  std::vector<PendingKeyframe> keyframes = decode_keyframes(kr, pngs, info.version);
  decode_pngs(pngs, source);
  auto map = std::make_shared<Map>();
  for (PendingKeyframe& k : keyframes) {
    if (k.id == kNoId || map->keyframe(k.id))
      fail(source, "inconsistent ids: keyframe id " + std::to_string(k.id) + " twice");
    if (k.frame) k.frame->grid = FeatureGrid(k.frame->keypoints, k.frame->width, k.frame->height, kGridCellPx);
    map->restore_keyframe(k.id, k.frame, k.T_w_c);
  }
  ByteReader lr(payloads[1], source, kSectionNames[1]);
  const std::size_t landmark_count = restore_landmarks(lr, *map);
  if (keyframes.size() != info.keyframes || landmark_count != info.landmarks)
    fail(source, "inconsistent: the header counts " + std::to_string(info.keyframes) + " keyframes and " +
                     std::to_string(info.landmarks) + " landmarks, the sections hold " +
                     std::to_string(keyframes.size()) + " and " + std::to_string(landmark_count));

  // The links must agree both ways: keypoint -> landmark as saved, landmark -> keypoint as rebuilt.
  for (const PendingKeyframe& k : keyframes) {
    const auto& rebuilt = map->keyframe(k.id)->landmarks;
    const auto bad = std::mismatch(k.landmarks.begin(), k.landmarks.end(), rebuilt.begin());
    if (bad.first != k.landmarks.end())
      fail(source, "inconsistent ids: keyframe " + std::to_string(k.id) + " keypoint " +
                       std::to_string(bad.first - k.landmarks.begin()) + " links landmark " +
                       std::to_string(*bad.first) + " but the observations give " + std::to_string(*bad.second));
  }
  for (const PendingKeyframe& k : keyframes) map->update_covisibility(k.id);
  for (const PendingKeyframe& k : keyframes) {
    if (k.parent != kNoId && (k.parent == k.id || !map->keyframe(k.parent)))
      fail(source, "inconsistent ids: keyframe " + std::to_string(k.id) + " has parent " + std::to_string(k.parent) +
                       ", which is not in the map");
    map->keyframe(k.id)->parent = k.parent;
  }

  // New ids continue the saved run's (ids erased before saving are never reused).
  if (info.next_keyframe_id < map->next_keyframe_id() || info.next_landmark_id < map->next_landmark_id())
    fail(source, "inconsistent ids: the header's next ids are below ids in use");
  map->restore_next_ids(info.next_keyframe_id, info.next_landmark_id);
  return {std::move(map), info.camera};
}

void save_map(const std::string& path, const Map& map, const CameraIntrinsics& camera, const std::string& created_by) {
  const std::vector<Bytes> chunks = encode_chunks(map, camera, created_by, path, kMapFileVersion);
  static std::atomic<unsigned> counter{0};
  const std::string tmp = path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
  auto give_up = [&](const std::string& what) {
    const std::string reason = std::strerror(errno);
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    fail(path, "cannot " + what + " (" + reason + ")");
  };
  {
    File f(std::fopen(tmp.c_str(), "wb"));
    if (!f) give_up("create the temporary file '" + tmp + "'");
    for (const Bytes& c : chunks)
      if (std::fwrite(c.data(), 1, c.size(), f.get()) != c.size()) give_up("write");
    // On disk before the rename, so that a power loss leaves either the old map or the new one.
    if (std::fflush(f.get()) != 0 || ::fsync(::fileno(f.get())) != 0) give_up("flush to disk");
    if (std::fclose(f.release()) != 0) give_up("close");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    fail(path, "cannot rename the temporary file into place (" + ec.message() + ")");
  }
}

LoadedMap load_map(const std::string& path) {
  File f = open_for_reading(path);
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read (" + ec.message() + ")");
  Bytes bytes;
  read_some(f.get(), bytes, static_cast<std::size_t>(size), path);
  return decode_map(bytes, path);
}

MapFileInfo read_map_info(const std::string& path) {
  File f = open_for_reading(path);
  Bytes bytes;
  read_some(f.get(), bytes, kPreambleBytes, path);
  if (bytes.size() == kPreambleBytes) {
    std::uint32_t length = 0;
    for (int i = 15; i >= 12; --i) length = length << 8 | bytes[static_cast<std::size_t>(i)];
    // A too long header is reported by decode_header, after the magic and version checks.
    if (length <= kMaxHeaderBytes) read_some(f.get(), bytes, std::size_t{length} + 4, path);
  }
  ByteReader r(bytes, path, "preamble");
  return decode_header(r, path);
}

}  // namespace qdslam
