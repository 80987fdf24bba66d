// qdslam-server's configuration: where frames come from (`source`), how the stages are scheduled
// (`pipeline`), how it is reached on the network (`transport`), what it writes on exit (`output`),
// the endpoints for other software (`integrations`: OpenIGTLink) and the SLAM configuration itself
// (`slam`, the same SystemConfig qdslam-run reads). Parsed by the reflective config system of
// core/base/config.hpp: unknown keys and out-of-range values are ConfigErrors naming file, key,
// value and the allowed range.
#pragma once

#include <string>
#include <vector>

#include "core/base/config.hpp"
#include "core/pipeline/system_config.hpp"
#include "server/integrations/viewer/viewer_config.hpp"

namespace qdslam::server {

struct SourceConfig {
  std::string kind = "dataset";
  // dataset / video
  std::string path;
  std::string format = "auto";
  std::string pace = "realtime";
  double speed = 1.0;
  int max_frames = 0;
  bool preload = false;
  // v4l2
  std::string device = "/dev/video0";
  int buffers = 4;
  // libcamera
  std::string camera_id;
  int camera_index = 0;
  std::string stream_role = "video_recording";
  // cameras (v4l2, libcamera)
  int width = 1280;
  int height = 720;
  std::string pixel_format = "auto";
  double fps = 30.0;
  int frame_timeout_ms = 2000;
  int reconnect_initial_ms = 250;
  int reconnect_max_ms = 8000;
  int reconnect_max_attempts = 0;
  // every kind
  std::string calibration;
  int queue_capacity = 2;
  int decode_threads = 2;

  template <class V>
  void visit(V& v) {
    v("kind", kind, "where frames come from", OneOf{"dataset", "video", "v4l2", "libcamera"});
    v("path", path, "dataset: folder (synth, TUM-style, KITTI); video: file");
    v("format", format, "dataset layout", OneOf{"auto", "synth", "tum", "kitti", "video"});
    v("pace", pace, "dataset/video: realtime = at the recorded frame rate, fast = as fast as tracking goes",
      OneOf{"realtime", "fast"});
    v("speed", speed,
      "dataset/video with pace realtime: replay at this multiple of the recorded rate (0.5 = half speed)",
      in_range(0.05, 20.0));
    v("max_frames", max_frames, "dataset/video: stop after N frames (0 = all)", at_least(0));
    v("preload", preload,
      "dataset/video: decode every frame into memory before the first is delivered, so that a paced replay "
      "hands frames over as a camera does instead of decoding files meanwhile (width x height x 3 bytes a frame)");
    v("device", device, "v4l2: device node");
    v("buffers", buffers, "v4l2: mmap buffers queued to the driver", in_range(2, 32));
    v("camera_id", camera_id, "libcamera: camera id (empty = by camera_index)");
    v("camera_index", camera_index, "libcamera: index in the camera list when camera_id is empty", in_range(0, 64));
    v("stream_role", stream_role, "libcamera: stream role", OneOf{"video_recording", "viewfinder"});
    v("width", width, "cameras: requested frame width (px)", in_range(32, 8192));
    v("height", height, "cameras: requested frame height (px)", in_range(32, 8192));
    v("pixel_format", pixel_format,
      "cameras: pixel format (auto = the first the device offers of yuyv, nv12, uyvy, bgr24, rgb24, bgrx32, mjpeg, "
      "gray8)",
      OneOf{"auto", "yuyv", "uyvy", "nv12", "mjpeg", "bgr24", "rgb24", "bgrx32", "gray8"});
    v("fps", fps,
      "cameras: requested frame rate (Hz, 0 = device default); dataset/video with pace realtime: the rate of a "
      "recording that has none (frames numbered, not timed)",
      in_range(0.0, 1000.0));
    v("frame_timeout_ms", frame_timeout_ms, "cameras: no frame for this long = device lost, reopen",
      in_range(100, 60000));
    v("reconnect_initial_ms", reconnect_initial_ms, "first reopen delay after the device is lost (doubles)",
      in_range(10, 60000));
    v("reconnect_max_ms", reconnect_max_ms, "longest reopen delay", in_range(10, 600000));
    v("reconnect_max_attempts", reconnect_max_attempts, "reopen attempts before giving up (0 = never give up)",
      at_least(0));
    v("calibration", calibration,
      "camera calibration file (OpenCV / ROS camera_info / ORB-SLAM YAML); empty = the data set's own");
    v("queue_capacity", queue_capacity, "camera -> tracking frames; when full the OLDEST frame is dropped",
      in_range(1, 64));
    v("decode_threads", decode_threads, "frames decoded / converted in parallel", in_range(1, 16));
  }
  void check() const;
};

struct TransportConfig {
  int domain_id = 0;
  std::string topic_namespace = "qdslam";
  std::string profile_file;
  std::string profile;
  std::string interfaces;
  std::string initial_peers;
  bool loopback_only = false;
  int status_period_ms = 1000;
  int dense_update_period_ms = 1000;
  int wait_for_subscribers = 0;
  int wait_for_subscribers_ms = 10000;

  template <class V>
  void visit(V& v) {
    v("domain_id", domain_id, "DDS domain (ROS_DOMAIN_ID)", in_range(0, 232));
    v("namespace", topic_namespace, "topic namespace: rt/<namespace>/camera_pose ...");
    v("profile_file", profile_file, "Fast DDS XML profile file (empty = built-in setup)");
    v("profile", profile, "participant profile name in profile_file");
    v("interfaces", interfaces, "built-in setup: comma-separated interface addresses allowed (empty = all)");
    v("initial_peers", initial_peers, "built-in setup: comma-separated unicast discovery peers");
    v("loopback_only", loopback_only, "force the loopback-only transport (tests, single-host setups)");
    v("status_period_ms", status_period_ms, "period of rt/<namespace>/status", in_range(50, 60000));
    v("dense_update_period_ms", dense_update_period_ms,
      "while exploring, publish the growing dense cloud on rt/<namespace>/dense_cloud at most this often, when it "
      "changed (0 = only finish_exploration's final cloud)",
      in_range(0, 600000));
    v("wait_for_subscribers", wait_for_subscribers,
      "before capture starts, wait for this many subscribers of camera_pose and dense_cloud (0 = start at once; for "
      "replays a recorder must see whole)",
      in_range(0, 100));
    v("wait_for_subscribers_ms", wait_for_subscribers_ms, "longest wait for them; then capture starts anyway",
      in_range(0, 600000));
  }
  void check() const;
};

struct OutputConfig {
  std::string directory = "qdslam-output";
  bool save_map_on_exit = false;
  bool save_cloud_on_exit = false;
  std::string cloud_format = "ply";

  template <class V>
  void visit(V& v) {
    v("directory", directory, "where exit saves go and relative save_map / save_cloud paths resolve");
    v("save_map_on_exit", save_map_on_exit, "write <directory>/map.qdmap when the server stops");
    v("save_cloud_on_exit", save_cloud_on_exit, "write <directory>/dense_cloud.<cloud_format> when the server stops");
    v("cloud_format", cloud_format, "format of the exit cloud", OneOf{"ply", "pcd"});
  }
};

struct PipelineConfig {
  std::string mapping = "threaded";

  template <class V>
  void visit(V& v) {
    v("mapping", mapping,
      "threaded: local mapping on its own thread, tracking never waits (cameras); sequential: each keyframe is "
      "mapped before the next frame is tracked (deterministic replays with source.pace fast)",
      OneOf{"threaded", "sequential"});
  }
};

// The OpenIGTLink endpoint (server/integrations/igtl_server.hpp, docs/integrations.md).
struct OpenIgtlinkConfig {
  bool enabled = false;
  std::string bind = "127.0.0.1";
  int port = 18944;
  int max_clients = 8;
  int send_timeout_ms = 5000;
  std::string pose_device = "Laparoscope";
  std::string dense_device = "DenseCloud";
  std::string sparse_device = "SparseMap";
  std::string path_device = "KeyframePath";
  std::string image_device = "LaparoscopeImage";
  std::string status_device = "qdslam";
  bool send_image = true;
  double image_scale = 0.5;
  int image_every = 1;
  int max_cloud_points = 1000000;

  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "serve OpenIGTLink (3D Slicer, PLUS, MITK) on bind:port");
    v("bind", bind, "IPv4 address to listen on (127.0.0.1 = this host only; 0.0.0.0 = every interface)");
    v("port", port, "TCP port (18944 is OpenIGTLink's; 0 = any free port)", in_range(0, 65535));
    v("max_clients", max_clients, "clients served at once; more are refused", in_range(1, 64));
    v("send_timeout_ms", send_timeout_ms, "a client whose socket takes no data for this long is disconnected",
      in_range(100, 600000));
    v("pose_device", pose_device, "TRANSFORM device name of the camera pose T_map_camera");
    v("dense_device", dense_device, "POLYDATA device name of the dense cloud");
    v("sparse_device", sparse_device, "POLYDATA device name of the sparse map");
    v("path_device", path_device, "POLYDATA device name of the keyframe path (one polyline)");
    v("image_device", image_device, "IMAGE device name of the current frame");
    v("status_device", status_device, "STRING and STATUS device name of the tracking state");
    v("send_image", send_image, "send the tracked frames as IMAGE messages");
    v("image_scale", image_scale, "frames are resized by this factor before sending", in_range(0.05, 1.0));
    v("image_every", image_every, "send every N-th tracked frame", in_range(1, 1000));
    v("max_cloud_points", max_cloud_points, "clouds larger than this are thinned to it by a regular stride (0 = all)",
      in_range(0, 100000000));
  }
  void check() const;
};

struct IntegrationsConfig {
  OpenIgtlinkConfig openigtlink;
  ViewerConfig viewer;  // the browser view (server/integrations/viewer/viewer_server.hpp)
  template <class V>
  void visit(V& v) {
    v.section("openigtlink", openigtlink);
    v.section("viewer", viewer);
  }
};

struct ServerConfig {
  SourceConfig source;
  PipelineConfig pipeline;
  TransportConfig transport;
  OutputConfig output;
  IntegrationsConfig integrations;
  SystemConfig slam;

  template <class V>
  void visit(V& v) {
    v.section("source", source);
    v.section("pipeline", pipeline);
    v.section("transport", transport);
    v.section("output", output);
    v.section("integrations", integrations);
    v.section("slam", slam);
  }
  void check() const;
};

// Reads a config file; absent keys keep their defaults. Throws ConfigError naming file, key,
// value and allowed range.
ServerConfig load_server_config(const std::string& path);
ServerConfig parse_server_config(const std::string& yaml_text, const std::string& source = "<text>");
// The effective configuration as commented YAML, loadable again (--print-config, get_config).
std::string print_server_config(const ServerConfig& cfg);

// Splits a comma-separated list, trimming blanks and dropping empty items.
std::vector<std::string> split_list(const std::string& text);

}  // namespace qdslam::server
