// Map files: complete round trip, determinism, id continuation, and every way a file can be bad
// (magic, version, truncation anywhere, flipped bytes, inconsistent links, missing file); version 1
// files (no keypoint colours) still load.
#include "core/map/map_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <opencv2/imgproc.hpp>

namespace qdslam {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<FrameData> make_frame(cv::RNG& rng, std::size_t index, int n) {
  auto f = std::make_shared<FrameData>();
  f->frame_index = index;
  f->timestamp = 0.04 * static_cast<double>(index) + 1e-7;
  f->width = 160;
  f->height = 120;
  f->level_scales = {1.0, 1.2, 1.44, 1.728};
  for (int i = 0; i < n; ++i) {
    cv::KeyPoint kp(cv::Point2f(rng.uniform(0.f, 160.f), rng.uniform(0.f, 120.f)), rng.uniform(7.f, 31.f),
                    rng.uniform(0.f, 360.f), rng.uniform(0.f, 1e-3f), rng.uniform(0, 4), i % 5 - 1);
    f->keypoints.push_back(kp);
    f->normalized.emplace_back(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
  }
  f->normalized[1].x() = std::numeric_limits<double>::quiet_NaN();  // failed undistortion marker
  f->descriptors.create(n, 32, CV_8U);
  rng.fill(f->descriptors, cv::RNG::UNIFORM, 0, 256);
  f->gray.create(120, 160, CV_8U);
  rng.fill(f->gray, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(f->gray, f->gray, cv::Size(5, 5), 1.0);
  f->valid_mask = cv::Mat(120, 160, CV_8U, cv::Scalar(0));
  cv::circle(f->valid_mask, {80, 60}, 55, cv::Scalar(255), cv::FILLED);
  f->instrument_mask = cv::Mat(120, 160, CV_8U, cv::Scalar(0));
  cv::line(f->instrument_mask, {0, 100}, {70, 70}, cv::Scalar(255), 12);
  f->color.create(120, 160, CV_8UC3);
  rng.fill(f->color, cv::RNG::UNIFORM, 0, 256);
  for (int i = 0; i < n; ++i) f->keypoint_colors.push_back(f->color.at<cv::Vec3b>(i % 120, (7 * i) % 160));
  f->thumbnail.create(30, 40, CV_32F);
  rng.fill(f->thumbnail, cv::RNG::NORMAL, 0.0, 0.1);
  f->grid = FeatureGrid(f->keypoints, f->width, f->height, 16);
  return f;
}

SE3d random_pose(cv::RNG& rng) {
  SE3d T = SE3d::Identity();
  T.linear() = Eigen::Quaterniond(rng.gaussian(1), rng.gaussian(1), rng.gaussian(1), rng.gaussian(1))
                   .normalized()
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
  return T;
}

CameraIntrinsics test_camera() {
  CameraIntrinsics c;
  c.width = 160;
  c.height = 120;
  c.fx = 150.5;
  c.fy = 151.25;
  c.cx = 79.5;
  c.cy = 60.125;
  c.dist = {-0.1, 0.02, 1e-4, -2e-4, 0.003};
  return c;
}

// Three keyframes with complete FrameData, landmarks seen by two or three of them, a spanning tree
// edited away from the default, and erased ids so the next ids are past the largest ones in use.
Map make_map() {
  cv::RNG rng(12345);
  Map map;
  for (int k = 0; k < 3; ++k)
    map.add_keyframe(make_frame(rng, 10 + 7 * static_cast<std::size_t>(k), 40), random_pose(rng));
  for (int i = 0; i < 15; ++i) {
    const LandmarkId l = map.add_landmark(Eigen::Vector3d(rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0), 5.0), 0);
    map.add_observation(l, 0, i);
    map.add_observation(l, 1, 20 + i);
    if (i % 3 == 0) map.add_observation(l, 2, 39 - i);
    map.update_landmark_appearance(l);
    map.landmark(l)->visible = 3 + i;
    map.landmark(l)->found = 2 + i / 2;
  }
  for (KeyframeId k = 0; k < 3; ++k) map.update_covisibility(k);
  map.keyframe(2)->parent = 1;
  const KeyframeId extra = map.add_keyframe(make_frame(rng, 99, 10), random_pose(rng));
  map.erase_keyframe(extra);
  map.erase_landmark(map.add_landmark(Eigen::Vector3d::Ones(), 0));
  return map;
}

void expect_mat_eq(const cv::Mat& a, const cv::Mat& b, const std::string& what) {
  SCOPED_TRACE(what);
  ASSERT_EQ(a.type(), b.type());
  ASSERT_EQ(a.size(), b.size());
  const std::size_t row = static_cast<std::size_t>(a.cols) * a.elemSize();
  for (int r = 0; r < a.rows; ++r) ASSERT_EQ(std::memcmp(a.ptr(r), b.ptr(r), row), 0) << "row " << r;
}

void expect_pose_eq(const SE3d& a, const SE3d& b) { EXPECT_LT((a.matrix() - b.matrix()).cwiseAbs().maxCoeff(), 1e-12); }

void expect_frame_eq(const FrameData& a, const FrameData& b) {
  EXPECT_EQ(a.frame_index, b.frame_index);
  EXPECT_EQ(a.timestamp, b.timestamp);
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.level_scales, b.level_scales);
  ASSERT_EQ(a.keypoints.size(), b.keypoints.size());
  for (std::size_t i = 0; i < a.keypoints.size(); ++i) {
    const cv::KeyPoint &p = a.keypoints[i], &q = b.keypoints[i];
    EXPECT_TRUE(p.pt == q.pt && p.size == q.size && p.angle == q.angle && p.response == q.response &&
                p.octave == q.octave && p.class_id == q.class_id)
        << "keypoint " << i;
  }
  ASSERT_EQ(a.normalized.size(), b.normalized.size());
  EXPECT_EQ(std::memcmp(a.normalized.data(), b.normalized.data(), a.normalized.size() * sizeof(Eigen::Vector2d)), 0);
  expect_mat_eq(a.descriptors, b.descriptors, "descriptors");
  expect_mat_eq(a.gray, b.gray, "gray");
  expect_mat_eq(a.valid_mask, b.valid_mask, "valid_mask");
  expect_mat_eq(a.instrument_mask, b.instrument_mask, "instrument_mask");
  expect_mat_eq(a.color, b.color, "color");
  expect_mat_eq(a.thumbnail, b.thumbnail, "thumbnail");
  EXPECT_EQ(a.keypoint_colors, b.keypoint_colors);
  // The rebuilt grid answers queries as the original does.
  for (const cv::KeyPoint& kp : a.keypoints) EXPECT_EQ(a.grid.query(kp.pt, 20.f), b.grid.query(kp.pt, 20.f));
}

void expect_map_eq(const Map& a, const Map& b) {
  ASSERT_EQ(a.keyframe_count(), b.keyframe_count());
  ASSERT_EQ(a.landmark_count(), b.landmark_count());
  EXPECT_EQ(a.next_keyframe_id(), b.next_keyframe_id());
  EXPECT_EQ(a.next_landmark_id(), b.next_landmark_id());
  for (const auto& [id, ka] : a.keyframes()) {
    SCOPED_TRACE("keyframe " + std::to_string(id));
    const Keyframe* kb = b.keyframe(id);
    ASSERT_NE(kb, nullptr);
    expect_pose_eq(ka.T_w_c, kb->T_w_c);
    EXPECT_EQ(ka.parent, kb->parent);
    EXPECT_EQ(ka.landmarks, kb->landmarks);
    ASSERT_EQ(ka.frame == nullptr, kb->frame == nullptr);
    if (ka.frame) expect_frame_eq(*ka.frame, *kb->frame);
    EXPECT_EQ(a.covisible(id), b.covisible(id));
    for (const auto& [other, unused] : a.keyframes())
      EXPECT_EQ(a.covisibility_weight(id, other), b.covisibility_weight(id, other)) << "with " << other;
  }
  for (const auto& [id, la] : a.landmarks()) {
    SCOPED_TRACE("landmark " + std::to_string(id));
    const Landmark* lb = b.landmark(id);
    ASSERT_NE(lb, nullptr);
    EXPECT_EQ(la.p_w, lb->p_w);
    expect_mat_eq(la.descriptor, lb->descriptor, "descriptor");
    EXPECT_EQ(la.observations, lb->observations);
    EXPECT_EQ(la.reference, lb->reference);
    EXPECT_EQ(la.normal, lb->normal);
    EXPECT_EQ(la.min_distance, lb->min_distance);
    EXPECT_EQ(la.max_distance, lb->max_distance);
    EXPECT_EQ(la.visible, lb->visible);
    EXPECT_EQ(la.found, lb->found);
    EXPECT_EQ(la.created_at_keyframe, lb->created_at_keyframe);
  }
}

// Runs `f`, which must throw an IoError whose message contains every one of `parts`.
void expect_io_error(const std::function<void()>& f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no IoError thrown";
  } catch (const IoError& e) {
    const std::string msg = e.what();
    for (const std::string& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  }
}

struct MapFile : ::testing::Test {
  fs::path dir;
  Map map = make_map();
  CameraIntrinsics camera = test_camera();

  void SetUp() override {
    dir = fs::temp_directory_path() / ("qdslam_map_file_test_" + std::to_string(::getpid()) + "_" +
                                       ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir);
    fs::create_directories(dir);
  }
  void TearDown() override { fs::remove_all(dir); }

  std::string write(const std::string& name, const std::vector<std::uint8_t>& bytes) const {
    const std::string path = (dir / name).string();
    std::ofstream(path, std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    return path;
  }

  // Offset of the payload of the section after `skip` others, and its length.
  static std::pair<std::size_t, std::size_t> section(const std::vector<std::uint8_t>& b, int skip) {
    auto u32 = [&](std::size_t at) {
      return static_cast<std::uint32_t>(b[at] | b[at + 1] << 8 | b[at + 2] << 16 | b[at + 3] << 24);
    };
    std::size_t at = 16 + u32(12) + 4;
    for (int s = 0;; ++s) {
      const std::size_t length = u32(at + 4) | static_cast<std::size_t>(u32(at + 8)) << 32;
      if (s == skip) return {at + 12, length};
      at += 12 + length + 4;
    }
  }
};

TEST(Crc32, MatchesTheStandardCheckValueAndABitwiseReference) {
  const std::string check = "123456789";
  EXPECT_EQ(crc32({reinterpret_cast<const std::uint8_t*>(check.data()), check.size()}), 0xCBF43926u);
  std::vector<std::uint8_t> data(1003);
  for (std::size_t i = 0; i < data.size(); ++i) data[i] = static_cast<std::uint8_t>(i * 131 + 7);
  std::uint32_t ref = ~0u;
  for (std::uint8_t byte : data) {
    ref ^= byte;
    for (int k = 0; k < 8; ++k) ref = (ref & 1u) ? 0xEDB88320u ^ (ref >> 1) : ref >> 1;
  }
  EXPECT_EQ(crc32(data), ~ref);
  const std::span<const std::uint8_t> all(data);
  EXPECT_EQ(crc32(all.subspan(500), crc32(all.first(500))), ~ref);
}

TEST_F(MapFile, RoundTripKeepsEveryField) {
  const std::string path = (dir / "run.qdmap").string();
  save_map(path, map, camera, "map_file_test");
  const LoadedMap loaded = load_map(path);
  ASSERT_NE(loaded.map, nullptr);
  EXPECT_EQ(loaded.camera.width, camera.width);
  EXPECT_EQ(loaded.camera.height, camera.height);
  EXPECT_EQ(loaded.camera.fx, camera.fx);
  EXPECT_EQ(loaded.camera.fy, camera.fy);
  EXPECT_EQ(loaded.camera.cx, camera.cx);
  EXPECT_EQ(loaded.camera.cy, camera.cy);
  EXPECT_EQ(loaded.camera.dist, camera.dist);
  expect_map_eq(map, *loaded.map);
  // The edited parent survives the covisibility rebuild (which would pick keyframe 0).
  EXPECT_EQ(loaded.map->keyframe(2)->parent, 1u);
  // Atomic write: nothing but the map is left in the folder.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

TEST_F(MapFile, EncodingIsDeterministicAndStableUnderReload) {
  const auto bytes = encode_map(map, camera);
  EXPECT_EQ(bytes, encode_map(map, camera));
  // Saving a reloaded map gives the same file except for the last bits of the quaternions
  // (rotation -> quaternion -> rotation is not bit-exact), and a second reload is still equal.
  const auto again = encode_map(*decode_map(bytes).map, camera);
  ASSERT_EQ(again.size(), bytes.size());
  const auto [lm_at, lm_len] = section(bytes, 1);
  EXPECT_TRUE(
      std::equal(bytes.begin() + static_cast<long>(lm_at), bytes.end(), again.begin() + static_cast<long>(lm_at)));
  expect_map_eq(map, *decode_map(again).map);
}

TEST_F(MapFile, IdsContinueAfterLoad) {
  const LoadedMap loaded = decode_map(encode_map(map, camera));
  EXPECT_EQ(map.next_keyframe_id(), 4u);   // keyframe 3 was erased
  EXPECT_EQ(map.next_landmark_id(), 16u);  // landmark 15 was erased
  EXPECT_EQ(loaded.map->add_keyframe(nullptr, SE3d::Identity()), 4u);
  EXPECT_EQ(loaded.map->add_landmark(Eigen::Vector3d::Zero(), 0), 16u);
  EXPECT_EQ(loaded.map->keyframe_count(), 4u);
  EXPECT_EQ(loaded.map->landmark_count(), 16u);
}

TEST_F(MapFile, KeyframeWithoutFrameRoundTrips) {
  Map m;
  m.restore_keyframe(5, nullptr, SE3d::Identity());
  const LoadedMap loaded = decode_map(encode_map(m, camera));
  ASSERT_NE(loaded.map->keyframe(5), nullptr);
  EXPECT_EQ(loaded.map->keyframe(5)->frame, nullptr);
  EXPECT_EQ(loaded.map->next_keyframe_id(), 6u);
}

TEST_F(MapFile, ReadMapInfoAgreesWithTheMap) {
  const std::string path = (dir / "info.qdmap").string();
  save_map(path, map, camera, "qdslam-run test");
  const MapFileInfo info = read_map_info(path);
  EXPECT_EQ(info.version, kMapFileVersion);
  EXPECT_EQ(info.keyframes, map.keyframe_count());
  EXPECT_EQ(info.landmarks, map.landmark_count());
  EXPECT_EQ(info.next_keyframe_id, map.next_keyframe_id());
  EXPECT_EQ(info.next_landmark_id, map.next_landmark_id());
  EXPECT_EQ(info.created_by, "qdslam-run test");
  EXPECT_EQ(info.camera.fx, camera.fx);
  EXPECT_EQ(info.camera.dist, camera.dist);
  EXPECT_EQ(info.camera.width, camera.width);
}

TEST_F(MapFile, BadMagicIsNotAQdslamMap) {
  auto bytes = encode_map(map, camera);
  bytes[3] = 'X';
  const std::string path = write("bad.qdmap", bytes);
  expect_io_error([&] { load_map(path); }, {path, "not a qdslam map"});
  expect_io_error([&] { read_map_info(path); }, {path, "not a qdslam map"});
  const std::string ply = write("cloud.ply", {'p', 'l', 'y', '\n'});
  expect_io_error([&] { load_map(ply); }, {ply, "not a qdslam map"});
}

TEST_F(MapFile, AnotherVersionNamesBothVersions) {
  auto bytes = encode_map(map, camera);
  bytes[8] = 4;
  const std::string path = write("v4.qdmap", bytes);
  expect_io_error([&] { load_map(path); }, {path, "map file version 4, this build reads versions 1 to 3"});
  expect_io_error([&] { read_map_info(path); }, {"map file version 4, this build reads versions 1 to 3"});
  bytes[8] = 0;
  expect_io_error([&] { decode_map(bytes); }, {"map file version 0"});
}

TEST_F(MapFile, VersionOneFilesStillLoadWithoutKeypointColours) {
  const auto v1 = encode_map(map, camera, "map_file_test", "<memory>", 1);
  const auto v3 = encode_map(map, camera, "map_file_test");
  EXPECT_LT(v1.size(), v3.size());
  const LoadedMap loaded = decode_map(v1);
  EXPECT_EQ(read_map_info(write("v1.qdmap", v1)).version, 1u);
  EXPECT_EQ(read_map_info(write("v3.qdmap", v3)).version, 3u);
  // Everything but the colours per keypoint and the instrument masks, which version 1 does not have.
  Map expected = map;
  for (const auto& [id, kf] : map.keyframes()) {
    if (!kf.frame) continue;
    auto f = std::make_shared<FrameData>(*kf.frame);
    f->keypoint_colors.clear();
    f->instrument_mask.release();
    expected.keyframe(id)->frame = f;
  }
  expect_map_eq(expected, *loaded.map);
}

TEST_F(MapFile, VersionTwoFilesStillLoadWithoutInstrumentMasks) {
  const auto v2 = encode_map(map, camera, "map_file_test", "<memory>", 2);
  EXPECT_EQ(read_map_info(write("v2.qdmap", v2)).version, 2u);
  const LoadedMap loaded = decode_map(v2);
  Map expected = map;
  std::size_t masks = 0;
  for (const auto& [id, kf] : map.keyframes()) {
    if (!kf.frame) continue;
    masks += kf.frame->instrument_mask.empty() ? 0 : 1;
    auto f = std::make_shared<FrameData>(*kf.frame);
    f->instrument_mask.release();
    expected.keyframe(id)->frame = f;
  }
  ASSERT_GT(masks, 0u) << "the fixture's keyframes carry instrument masks, which version 3 keeps";
  expect_map_eq(expected, *loaded.map);
  expect_map_eq(map, *decode_map(encode_map(map, camera, "map_file_test")).map);
}

TEST_F(MapFile, TruncationAnywhereIsATruncatedError) {
  const auto bytes = encode_map(map, camera);
  ASSERT_GT(bytes.size(), 20000u);
  for (std::size_t n = 0; n < bytes.size(); n += 97) {
    SCOPED_TRACE("truncated to " + std::to_string(n) + " bytes");
    expect_io_error([&] { decode_map({bytes.data(), n}); }, {"truncated"});
  }
  const auto [kf_at, kf_len] = section(bytes, 0);
  const auto [lm_at, lm_len] = section(bytes, 1);
  const std::vector<std::uint8_t> cut_kf(bytes.begin(), bytes.begin() + static_cast<long>(kf_at + kf_len / 2));
  const std::string path = write("cut.qdmap", cut_kf);
  expect_io_error([&] { load_map(path); }, {path, "truncated", "KFRM section"});
  const std::vector<std::uint8_t> cut_lm(bytes.begin(), bytes.begin() + static_cast<long>(lm_at + lm_len / 2));
  expect_io_error([&] { load_map(write("cut2.qdmap", cut_lm)); }, {"truncated", "LMRK section"});
  const std::vector<std::uint8_t> no_end(bytes.begin(), bytes.begin() + static_cast<long>(lm_at + lm_len + 4));
  expect_io_error([&] { load_map(write("cut3.qdmap", no_end)); }, {"truncated", "END section missing"});
  expect_io_error(
      [&] {
        read_map_info(write("cut4.qdmap", {bytes.begin(), bytes.begin() + 30}));
      },
      {"truncated", "header"});
}

TEST_F(MapFile, FlippedPayloadByteIsAChecksumErrorNamingTheSection) {
  const auto bytes = encode_map(map, camera);
  for (const auto& [skip, name] : {std::pair{0, "KFRM"}, std::pair{1, "LMRK"}}) {
    const auto [at, length] = section(bytes, skip);
    auto bad = bytes;
    bad[at + length / 2] ^= 0x10;
    expect_io_error([&] { load_map(write("flip.qdmap", bad)); },
                    {"corrupt " + std::string(name) + " section", "checksum"});
  }
  auto bad = bytes;
  bad[16 + 8] ^= 0x01;  // inside fx
  expect_io_error([&] { read_map_info(write("flip_header.qdmap", bad)); }, {"corrupt header", "checksum"});
  bad = bytes;
  bad.push_back(0);
  expect_io_error([&] { decode_map(bad); }, {"after the END section"});
}

// Damage that the section checksum cannot see (the checksum is recomputed after the flip), as from
// a buggy writer: every outcome is a clean load or an IoError, and a broken PNG names its image.
TEST_F(MapFile, DamageBehindAValidChecksumIsHandled) {
  const auto bytes = encode_map(map, camera);
  const auto [at, length] = section(bytes, 0);
  auto with_flip = [&](std::size_t offset) {
    auto bad = bytes;
    bad[at + offset] ^= 0x5a;
    const std::uint32_t crc = crc32({bad.data() + at, length});
    for (std::size_t i = 0; i < 4; ++i) bad[at + length + i] = static_cast<std::uint8_t>(crc >> (8 * i));
    return bad;
  };
  for (std::size_t offset = 0; offset < length; offset += 1999) {
    SCOPED_TRACE("flip at payload offset " + std::to_string(offset));
    try {
      decode_map(with_flip(offset));
    } catch (const IoError&) {
    }
  }
  const std::array<std::uint8_t, 4> png_magic{0x89, 'P', 'N', 'G'};
  std::vector<std::size_t> pngs;
  for (auto it = bytes.begin() + static_cast<long>(at); it != bytes.begin() + static_cast<long>(at + length); ++it) {
    it = std::search(it, bytes.begin() + static_cast<long>(at + length), png_magic.begin(), png_magic.end());
    if (it == bytes.begin() + static_cast<long>(at + length)) break;
    pngs.push_back(static_cast<std::size_t>(it - bytes.begin()) - at);
  }
  ASSERT_EQ(pngs.size(), 12u);  // gray, valid mask, colour and instrument mask of three keyframes
  expect_io_error([&] { decode_map(with_flip(pngs[6] + 2000)); }, {"corrupt colour image", "keyframe 2 of 3"});
}

TEST_F(MapFile, InconsistentLinksAreRejected) {
  Map slot_mismatch = make_map();
  slot_mismatch.keyframe(2)->landmarks[0] = 4;  // landmark 4 does not observe keyframe 2 keypoint 0
  expect_io_error([&] { decode_map(encode_map(slot_mismatch, camera)); },
                  {"inconsistent ids", "keyframe 2 keypoint 0", "landmark 4"});
  Map bad_parent = make_map();
  bad_parent.keyframe(1)->parent = 77;
  expect_io_error([&] { decode_map(encode_map(bad_parent, camera)); }, {"inconsistent ids", "parent 77"});
  Map bad_frame = make_map();
  auto frame = std::make_shared<FrameData>(*bad_frame.keyframe(0)->frame);
  frame->normalized.pop_back();
  bad_frame.keyframe(0)->frame = frame;
  expect_io_error([&] { save_map((dir / "x.qdmap").string(), bad_frame, camera); },
                  {"x.qdmap", "cannot save keyframe 0", "normalized"});
}

TEST_F(MapFile, MissingFileAndUnwritablePathNameThePath) {
  const std::string missing = (dir / "nope.qdmap").string();
  expect_io_error([&] { load_map(missing); }, {missing, "cannot open"});
  expect_io_error([&] { read_map_info(missing); }, {missing, "cannot open"});
  const std::string unwritable = (dir / "no_such_dir" / "m.qdmap").string();
  expect_io_error([&] { save_map(unwritable, map, camera); }, {unwritable, "cannot create"});
}

TEST_F(MapFile, SavingReplacesAnExistingMap) {
  const std::string path = (dir / "m.qdmap").string();
  save_map(path, Map{}, camera);
  EXPECT_EQ(read_map_info(path).keyframes, 0u);
  save_map(path, map, camera);
  EXPECT_EQ(read_map_info(path).keyframes, 3u);
  expect_map_eq(map, *load_map(path).map);
}

}  // namespace
}  // namespace qdslam
