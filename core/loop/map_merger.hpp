// Map merging: the atlas's inactive maps (those tracking lost and left behind, core/mapping's
// LocalMapper::atlas()) are searched for the place of each new keyframe of the active map. A
// keyframe whose place an atlas map holds (bag-of-words candidates from that map's keyframe
// database, then the Sim3 and guided search of place_match.hpp) brings the whole atlas map into the
// active one: its keyframes and landmarks are carried over by the Sim3 into the active map's world
// and scale, the matched landmarks are fused, and a welding bundle adjustment around the seam and
// a bounded global one follow.
//
// The atlas map goes into the active one, not the other way: the ids tracking holds (its reference
// keyframe, the landmarks it matched) stay valid, and the next snapshot tracking reads is simply a
// newer version of its map. The merged map's keyframes get new ids; Map::merges() says which.
//
// It runs on local mapping's thread after loop closing, like it, and mutates only the active map
// (and reads the atlas maps, which nothing else touches while they are inactive).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/loop/loop_config.hpp"
#include "core/loop/place_match.hpp"
#include "core/map/map.hpp"
#include "core/mapping/bundle_adjustment.hpp"
#include "core/place/keyframe_database.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam {

struct MergeReport {
  bool searched = false;  // the keyframe was compared with the atlas maps' places
  int candidates = 0;     // candidates verified
  bool merged = false;
  std::uint64_t active_map = 0, merged_map = 0;
  KeyframeId keyframe = kNoId;        // the active map's new keyframe
  KeyframeId match_keyframe = kNoId;  // its place in the merged map (the merged map's id)
  std::size_t frame_index = 0, match_frame_index = 0;
  int bow_matches = 0, sim3_inliers = 0, place_matches = 0;  // of the accepted (or best rejected) candidate
  double scale = 1.0;  // of the Sim3 that carried the merged map: active-map units per merged-map unit
  int keyframes_added = 0, landmarks_added = 0, fused = 0;
  BundleAdjustmentReport welding_ba, global_ba;
  bool ba_deferred = false;                       // the global BA is left to the background (set_defer_global_ba)
  double detect_ms = 0, merge_ms = 0, ba_ms = 0;  // thread CPU time
  std::string message;
};

class MapMerger {
 public:
  MapMerger(const LoopConfig& config, const PinholeCamera& camera, std::shared_ptr<const Vocabulary> vocabulary);

  // After keyframe `kf` was inserted into `active`: searches the atlas maps for its place and
  // merges the first verified one into `active` (report.merged_map: remove it from the atlas).
  // `stop` cuts the global BA short (as loop closing's).
  MergeReport process(Map& active, KeyframeId kf, const std::vector<std::shared_ptr<Map>>& atlas,
                      const std::atomic<bool>* stop = nullptr);

  std::size_t maps_merged() const { return merged_; }
  // The global BA after a merge is left to the caller (GlobalBaStage), as LoopCloser's.
  void set_defer_global_ba(bool defer) { defer_ba_ = defer; }

 private:
  // An atlas map's place-recognition data: built once when the map is first searched (it does not
  // change while inactive), dropped when the map leaves the atlas.
  struct Places {
    explicit Places(std::size_t num_words) : db(num_words) {}
    KeyframeDatabase db;
    std::unordered_map<KeyframeId, PlaceWords> words;
  };
  Places& places_of(const Map& map);
  void merge(Map& active, KeyframeId kf, const Map& other, KeyframeId cand, const PlaceMatch& v, MergeReport& report,
             const std::atomic<bool>* stop);

  LoopConfig config_;
  PinholeCamera camera_;
  std::shared_ptr<const Vocabulary> vocabulary_;
  bool defer_ba_ = false;
  std::unordered_map<std::uint64_t, std::unique_ptr<Places>> places_;  // by atlas map id
  // Bags of words of the active map's keyframes (their neighbours' scores set the bar).
  std::uint64_t active_id_ = 0;
  std::unordered_map<KeyframeId, BowVector> active_bow_;
  std::size_t merged_ = 0;
};

}  // namespace qdslam
