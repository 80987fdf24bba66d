// Settings of the browser view (integrations.viewer in the server config; qdslam-view's options).
#pragma once

#include <string>

#include "core/base/config.hpp"

namespace qdslam::server {

struct ViewerConfig {
  bool enabled = false;
  std::string bind = "127.0.0.1";
  int port = 8088;
  int max_clients = 8;
  int send_timeout_ms = 5000;
  int max_cloud_points = 500000;
  int max_sparse_points = 200000;
  bool send_image = true;
  double image_scale = 0.5;
  double image_rate_hz = 10;
  int jpeg_quality = 80;
  std::string web_root;
  std::string three_dir = "/usr/share/javascript/three";

  template <class V>
  void visit(V& v) {
    v("enabled", enabled, "serve the browser view (HTTP + WebSocket) on bind:port");
    v("bind", bind, "IPv4 address to listen on (127.0.0.1 = this host only; 0.0.0.0 = every interface)");
    v("port", port, "TCP port of the page and its WebSocket (0 = any free port)", in_range(0, 65535));
    v("max_clients", max_clients, "browser connections served at once; more are refused (HTTP 503)", in_range(1, 64));
    v("send_timeout_ms", send_timeout_ms, "a browser that takes no data for this long is disconnected",
      in_range(100, 600000));
    v("max_cloud_points", max_cloud_points,
      "dense clouds larger than this are thinned to it by a regular stride before sending (0 = all)",
      in_range(0, 100000000));
    v("max_sparse_points", max_sparse_points, "the same for the sparse map (0 = all)", in_range(0, 100000000));
    v("send_image", send_image, "send the tracked frames (JPEG) with their tracked features");
    v("image_scale", image_scale, "frames are resized by this factor before sending", in_range(0.05, 1.0));
    v("image_rate_hz", image_rate_hz, "at most this many frames a second are encoded and sent", in_range(0.1, 120.0));
    v("jpeg_quality", jpeg_quality, "JPEG quality of the frames", in_range(10, 100));
    v("web_root", web_root,
      "folder holding the page (index.html, viewer.js, viewer.css); empty = the installed one "
      "(share/qdslam/viewer) or the source tree's");
    v("three_dir", three_dir,
      "folder of three.js (Debian's libjs-three): build/three.module.js and "
      "examples/jsm/controls/OrbitControls.js are served from it");
  }
  // Throws ConfigError naming integrations.viewer.bind when it is not an IPv4 address.
  void check() const;
};

}  // namespace qdslam::server
