// Map files: save a whole map (keyframes with their features and images, landmarks, the spanning
// tree) so that a run can be reloaded to continue mapping, to localise only, or to be densified
// offline (`qdslam-densify map`).
//
// Format, version 3 (still read: version 2, which lacks the instrument masks, and version 1, which
// also lacks the keypoint colours). Every number is
// little-endian; f32/f64 are IEEE-754 bit patterns.
//
//   "QDSLAMMP"                      8-byte magic
//   u32 format version              (3)
//   u32 header length H             bytes of the header that follows
//   header (H bytes):
//     i32 width, i32 height, f64 fx, fy, cx, cy, f64 dist[5] (k1 k2 p1 p2 k3)
//     u64 keyframe count, u64 landmark count
//     u32 next keyframe id, u32 next landmark id
//     str created_by                (a str is u32 length + UTF-8 bytes)
//     (a reader ignores header bytes past the fields it knows)
//   u32 CRC-32 of the header
//   sections, in this order, each {u32 tag, u64 length L, L payload bytes, u32 CRC-32 of payload}:
//     "KFRM" keyframes, "LMRK" landmarks, "END " (empty; nothing may follow it).
//   A tag is its four ASCII characters read as a little-endian u32, so a hex dump shows the name.
//
// KFRM payload: u64 count, then per keyframe (ascending id):
//   u32 id, u32 parent (0xffffffff = none), f64 tx ty tz qx qy qz qw (T_w_c),
//   u8 has_frame; if 1, the FrameData:
//     u64 frame_index, f64 timestamp, i32 width, i32 height,
//     u32 L + f64[L] level_scales,
//     u32 N + N keypoints {f32 x, y, size, angle, response, i32 octave, i32 class_id},
//     mat descriptors (N x 32 CV_8U), u32 N + N {f64 x, y} normalized,
//     mat gray, mat valid_mask, mat color (PNG if 8/16-bit with 1, 3 or 4 channels, else raw),
//     mat thumbnail (raw CV_32F),
//     u32 C + C {u8 b, g, r} keypoint colours (C is 0 or N; absent in version 1),
//     mat instrument_mask (absent in versions 1 and 2),
//   u32 N + N u32 landmark id per keypoint (0xffffffff = unmatched).
// LMRK payload: u64 count, then per landmark (ascending id):
//   u32 id, f64 p_w[3], mat descriptor, u32 M + M {u32 keyframe, i32 keypoint} observations,
//   u32 reference keyframe, f64 normal[3], f64 min_distance, max_distance, i32 visible, i32 found,
//   u64 created_at_keyframe.
// mat: u8 encoding (0 absent, 1 PNG, 2 raw), and unless absent i32 OpenCV type, i32 rows, i32 cols,
//   then PNG: u64 length + the PNG file; raw: rows*cols*elemSize bytes, row-major, little-endian.
//
// Not stored, rebuilt on load: covisibility weights (from the observations; then each keyframe's
// saved parent is put back), each frame's FeatureGrid (16 px cells).
// CRC-32 is the IEEE 802.3 / zlib one (reflected polynomial 0xEDB88320).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/base/crc32.hpp"  // crc32, which the format uses
#include "core/geometry/camera.hpp"
#include "core/map/map.hpp"

namespace qdslam {

inline constexpr std::uint32_t kMapFileVersion = 3;        // what save_map writes
inline constexpr std::uint32_t kOldestMapFileVersion = 1;  // the oldest load_map reads

struct MapFileInfo {
  std::uint32_t version = 0;
  std::size_t keyframes = 0, landmarks = 0;
  CameraIntrinsics camera;
  std::string created_by;
  KeyframeId next_keyframe_id = 0;
  LandmarkId next_landmark_id = 0;
};

struct LoadedMap {
  std::shared_ptr<Map> map;
  CameraIntrinsics camera;
};

// Writes atomically (a temporary file in the same folder, flushed to disk, then renamed over
// `path`), so a crash mid-save never leaves a half-written map under the final name.
// Throws IoError naming the file (unwritable, or a keyframe whose FrameData is inconsistent).
// `created_by` is recorded in the header (e.g. the program and its settings).
void save_map(const std::string& path, const Map& map, const CameraIntrinsics& camera,
              const std::string& created_by = "qdslam");

// Throws IoError naming the file and the problem: missing / unreadable, not a qdslam map (magic),
// another format version, truncated (naming the section), corrupt (checksum mismatch naming the
// section), inconsistent ids or sizes.
LoadedMap load_map(const std::string& path);

// Reads only the preamble and header (fast, whatever the map's size). Same errors as load_map for
// the part it reads.
MapFileInfo read_map_info(const std::string& path);

// The in-memory forms behind save_map / load_map (tests, transport). `source` names the data in
// error messages (a file path, or e.g. "<memory>"). `version` may name an older format the reader
// still accepts (its tests write one that way); what that format lacks is not written.
std::vector<std::uint8_t> encode_map(const Map& map, const CameraIntrinsics& camera,
                                     const std::string& created_by = "qdslam", const std::string& source = "<memory>",
                                     std::uint32_t version = kMapFileVersion);
LoadedMap decode_map(std::span<const std::uint8_t> bytes, const std::string& source = "<memory>");

}  // namespace qdslam
