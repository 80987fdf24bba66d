// The tracking stage: one frame in, a pose (or a state with its reason) out, at frame rate.
// It reads the map only through immutable snapshots and never waits for local mapping; what the
// map should learn (initial map, new keyframes) leaves as a MappingRequest.
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <unordered_map>
#include <unordered_set>

#include "core/map/map_messages.hpp"
#include "core/place/keyframe_database.hpp"
#include "core/place/vocabulary.hpp"
#include "core/tracking/frame_builder.hpp"
#include "core/tracking/initializer.hpp"
#include "core/tracking/tracker_config.hpp"
#include "core/tracking/tracking_config.hpp"

namespace qdslam {

enum class TrackingState { kNotInitialized, kInitializing, kOk, kLost, kRelocalized };
const char* to_string(TrackingState s);

// CPU time of the tracking thread per step of one frame (ms, CLOCK_THREAD_CPUTIME_ID).
struct TrackingProfile {
  double frame_ms = 0;      // pre-processing, ORB extraction, undistortion, grid (the sum of the next three)
  FrameBuildTimes frame;
  double motion_ms = 0;     // motion-model or reference-keyframe tracking
  double local_map_ms = 0;  // local-map tracking (or relocalisation when LOST)
  double pose_ms = 0;       // of motion_ms and local_map_ms: the pose optimisations
  double other_ms = 0;      // initialisation, keyframe decision, bookkeeping
  double total_ms = 0;
  // Of total_ms, what the call's parallel work (the pyramid's levels, the projection searches) ran
  // on TBB's worker threads: a caller timing the call by its own thread's CPU clock adds this.
  double other_threads_ms = 0;
};

struct TrackingOutput {
  std::size_t frame_index = 0;
  double timestamp = 0.0;
  TrackingState state = TrackingState::kNotInitialized;
  bool state_changed = false;
  bool skipped = false;            // the frame was not used (bad input); `reason` says why
  std::string reason;              // why the state is what it is (always set when it changed or skipped)
  std::optional<SE3d> T_w_c;       // when OK or RELOCALIZED
  // With T_w_c: the reference keyframe of `map` and the pose relative to it, so that a trajectory
  // can follow the keyframe's later (bundle-adjusted) pose (RefinedTrajectory).
  KeyframeId reference = kNoId;
  SE3d T_c_ref = SE3d::Identity();
  int features = 0;
  int tracked = 0;                 // inlier landmark matches
  // With T_w_c: where the tracked landmarks' features are (pixels of the distorted image), for viewers.
  std::vector<cv::Point2f> tracked_points;
  std::optional<MappingRequest> request;
  MapSnapshotPtr map;              // the snapshot the tracker now works on (new after initialisation)
  TrackingProfile cpu;             // CPU time of this call per step (its thread, and the ORB levels other threads ran)
};

// Large class: the tracking state machine (initialising, tracking, lost, relocalising) and the
// per-frame steps that move it — motion model, reference keyframe, local map, relocalisation,
// the keyframe decision — all read and update the same state (the current snapshot, the last
// frame and its matches, the velocity, the landmark visibility counts since the last keyframe).
// The algorithms they call are their own units: FrameBuilder, Initializer, search, the pose
// optimiser, the vocabulary. (Relocalisation's keyframe ranking is the part that could leave next.)
class Tracker {
 public:
  Tracker(const TrackerConfig& config, const PinholeCamera& camera);

  // `latest` is the newest snapshot local mapping has published (may be null or older than ours);
  // `mapping_accepts` is false while local mapping's queue is full (then no keyframe is requested).
  // `mask` (optional) is a data set's field-of-view mask.
  TrackingOutput process(const cv::Mat& image, std::size_t frame_index, double timestamp, const MapSnapshotPtr& latest,
                         bool mapping_accepts = true, const cv::Mat& mask = {});

  // The frames of keyframe requests leave their densification masks to the mapping stage:
  // frame_builder().with_densification_masks() (thread-safe) before the keyframe joins the map.
  const FrameBuilder& frame_builder() const { return builder_; }

  TrackingState state() const { return state_; }
  void reset(const std::string& reason);
  // Tracks against a map loaded from a file: the tracker starts LOST and relocalises.
  void use_loaded_map(const MapSnapshotPtr& map);

 private:
  struct LastFrame {
    FrameDataPtr frame;
    SE3d T_c_w;
    std::vector<LandmarkId> matches;
    KeyframeId reference = kNoId;
    SE3d T_c_ref;  // pose relative to the reference keyframe, to re-anchor after bundle adjustment
  };

  TrackingOutput process_frame(const cv::Mat& image, std::size_t frame_index, double timestamp,
                               const MapSnapshotPtr& latest, bool mapping_accepts, const cv::Mat& mask);
  void set_state(TrackingOutput& out, TrackingState s, const std::string& reason);
  void try_initialize(const FrameDataPtr& frame, TrackingOutput& out);
  bool track_with_motion(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches);
  bool track_reference(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches);
  int track_local_map(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches, KeyframeId& reference);
  bool relocalize(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches, KeyframeId& reference,
                  std::string& why);
  int optimize(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches) const;
  bool need_keyframe(int tracked, KeyframeId reference, bool mapping_accepts, std::size_t frame_index,
                     const SE3d& T_c_w) const;
  void reanchor_last_frame();

  TrackingConfig cfg_;
  FrameBuilder builder_;
  TrackingState state_ = TrackingState::kNotInitialized;
  MapSnapshotPtr map_;

  // Initialisation.
  FrameDataPtr init_ref_;
  std::vector<cv::Point2f> init_prev_matched_;
  std::size_t init_ref_age_ = 0;

  std::optional<LastFrame> last_;
  std::optional<SE3d> velocity_;  // T_cur_last of the last tracked step
  std::size_t last_keyframe_frame_ = 0;
  int tracked_peak_ = 0;  // the most landmarks a frame tracked since the last keyframe request
  double last_timestamp_ = -1e300;
  bool have_timestamp_ = false;
  std::size_t lost_frames_ = 0;
  double lost_since_ = 0;  // timestamp of the first lost frame
  // The map tracking was lost in when it started a new one: until the new map initialises (and
  // again if a new map is lost while young), each frame also tries to relocalise there.
  MapSnapshotPtr previous_;
  bool previous_retired_ = false;  // a new map initialised since: local mapping keeps previous_ in its atlas
  // Relocalisation in previous_ (tried while initialising a new map).
  bool return_to_previous(const FrameData& f, SE3d& T_c_w, std::vector<LandmarkId>& matches, KeyframeId& reference,
                          std::string& why);
  std::unordered_map<LandmarkId, std::pair<int, int>> visibility_;  // since the last keyframe request
  // Scratch of track_local_map: landmark id -> the call that last listed it.
  std::vector<std::uint32_t> stamps_;
  std::uint32_t stamp_ = 0;
  // CPU time of optimize() since process() began (TrackingProfile::pose_ms).
  mutable double pose_cpu_ms_ = 0;
  double helper_cpu_ms_ = 0;  // of this process() call: CPU its projection searches ran on other threads
  // Relocalisation's keyframe ranking: the vocabulary (null = thumbnails) and the bag-of-words
  // vector of each keyframe of the map with id bow_map_, computed when first needed.
  // Keyframes' vectors are computed when tracking asks for the keyframe (a millisecond then, not
  // a stall of one per keyframe at the first loss), kept by frame until the keyframe is found in a map.
  std::shared_ptr<const Vocabulary> vocabulary_;
  std::unordered_map<KeyframeId, BowVector> bow_;
  std::uint64_t bow_map_ = 0;
  struct PendingBow {
    double timestamp;
    BowVector bow;
  };
  std::unordered_map<std::size_t, PendingBow> pending_bow_;  // by frame index
  void adopt_pending_bow();  // moves pending vectors to the keyframes of map_ that now hold those frames
  const BowVector& keyframe_bow(const MapSnapshot::KeyframeView& kf);  // after adopt_pending_bow()
  // Relocalisation's inverted index over the keyframes of the map with id places_map_.
  std::unique_ptr<KeyframeDatabase> places_;
  std::unordered_set<KeyframeId> indexed_;
  std::uint64_t places_map_ = 0;
};

}  // namespace qdslam
