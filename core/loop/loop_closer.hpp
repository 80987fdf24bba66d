// The loop-closing stage: after local mapping has inserted a keyframe, it asks place recognition
// whether the camera is back at a place the map already holds under other landmarks, verifies
// the candidate geometrically (a Sim3 from matched landmarks, then a guided search in the
// candidate's neighbourhood), and closes the loop: the new keyframe's neighbourhood is moved onto
// the old place, duplicated landmarks are fused, the essential graph is optimised over Sim3 poses
// and a bounded global bundle adjustment follows.
//
// It runs on local mapping's thread, right after local mapping, and mutates the map there: the
// map keeps one owner (DESIGN.md rule 1) and every snapshot tracking reads is consistent. Tracking
// never waits for it; while a loop is being closed local mapping accepts no keyframe (tracking
// keeps tracking the published map), and the global BA stops early when `stop` is raised.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "core/geometry/camera.hpp"
#include "core/loop/loop_config.hpp"
#include "core/loop/place_match.hpp"
#include "core/loop/pose_graph.hpp"
#include "core/map/map.hpp"
#include "core/mapping/bundle_adjustment.hpp"
#include "core/place/keyframe_database.hpp"
#include "core/place/vocabulary.hpp"

namespace qdslam {

struct LoopReport {
  bool searched = false;              // the keyframe was compared with the map's places
  int candidates = 0;                 // place-recognition candidates verified
  bool closed = false;
  KeyframeId keyframe = kNoId, loop_keyframe = kNoId;
  std::size_t frame_index = 0, loop_frame_index = 0;  // the two keyframes' frames
  int bow_matches = 0, sim3_inliers = 0, loop_matches = 0;  // of the accepted (or best rejected) candidate
  int fused = 0;                      // landmarks merged with the old place's
  int corrected_keyframes = 0;        // the new keyframe's neighbourhood, moved by the Sim3
  double scale = 1.0;                 // of the loop's Sim3 (the scale drift it removed)
  double correction_m = 0.0;          // how far the new keyframe moved
  PoseGraphReport graph;
  BundleAdjustmentReport ba;
  bool ba_deferred = false;                         // the global BA is left to the background (set_defer_global_ba)
  double detect_ms = 0, correct_ms = 0, ba_ms = 0;  // thread CPU time
  std::string message;
};

// Large class: detection (keyframe database, bag-of-words per keyframe), geometric verification
// (Sim3 and guided matching) and correction (landmark fusion, pose graph, global BA) of one loop
// share the candidate's matches and the loop edges closed before; the solvers themselves are
// separate (sim3_solver, pose_graph, mapping's bundle adjustment).
class LoopCloser {
 public:
  LoopCloser(const LoopConfig& config, const PinholeCamera& camera, std::shared_ptr<const Vocabulary> vocabulary);

  // Call with the map owner's map after keyframe `kf` has been inserted (and nothing else is
  // using the map). A map with another id than the previous call's starts a new database.
  LoopReport process(Map& map, KeyframeId kf, const std::atomic<bool>* stop = nullptr);

  std::size_t loops_closed() const { return loops_closed_; }
  std::size_t indexed_keyframes() const { return db_.size(); }
  // The global BA after a loop is left to the caller (GlobalBaStage): process() refreshes the
  // moved landmarks' appearance instead and sets LoopReport::ba_deferred.
  void set_defer_global_ba(bool defer) { defer_ba_ = defer; }

 private:
  void sync(const Map& map);
  const PlaceWords& words(const Keyframe& kf);
  void close(Map& map, KeyframeId kf, KeyframeId candidate, const PlaceMatch& v, LoopReport& report,
             const std::atomic<bool>* stop);

  LoopConfig config_;
  PinholeCamera camera_;
  std::shared_ptr<const Vocabulary> vocabulary_;
  bool defer_ba_ = false;
  KeyframeDatabase db_;
  std::unordered_map<KeyframeId, PlaceWords> words_;
  std::uint64_t map_id_ = 0;
  bool have_map_ = false;
  std::set<std::pair<KeyframeId, KeyframeId>> loop_edges_;  // of loops closed before, kept in the graph
  KeyframeId last_loop_ = kNoId;
  std::size_t loops_closed_ = 0;
};

}  // namespace qdslam
