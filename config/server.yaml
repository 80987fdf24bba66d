# qdslam-server on a V4L2 laparoscope (UVC camera head or an HDMI/SDI capture card).
# Only what differs from the defaults is set here; `qdslam-server --config FILE --print-config`
# prints every key with its default and allowed range, `--check-config` checks this file, its files,
# the plugins and opens the camera once. Keys are documented in docs/server.md.
source:
  kind: v4l2                 # dataset | video | v4l2 | libcamera
  device: /dev/video0        # `v4l2-ctl --list-devices` shows which node is the capture node
  width: 1280                # must match the calibration below (the server refuses to start otherwise)
  height: 720
  pixel_format: auto         # auto prefers uncompressed (yuyv, nv12 ...) and falls back to mjpeg
  fps: 30
  buffers: 4                 # mmap buffers queued to the driver
  frame_timeout_ms: 2000     # no frame for this long = the device is treated as unplugged
  reconnect_initial_ms: 250  # then it is reopened after 250 ms, 500 ms, 1 s ... up to reconnect_max_ms
  reconnect_max_ms: 8000
  reconnect_max_attempts: 0  # 0 = keep trying (the status says source_state "reconnecting")
  # OpenCV / ROS camera_info / ORB-SLAM calibration of this camera at this size (e.g. from
  # `camera_calibration` of ROS or OpenCV's calibration sample). Required for cameras.
  calibration: /etc/qdslam/laparoscope_1280x720.yaml
  queue_capacity: 2          # camera -> tracking; when tracking falls behind the OLDEST frame is dropped
  decode_threads: 2          # MJPEG decode / YUV conversion in parallel

integrations:
  openigtlink:               # 3D Slicer, PLUS, MITK on port 18944 (docs/integrations.md)
    enabled: false
    bind: 127.0.0.1          # the navigation workstation's side of the OR network to serve it there
    port: 18944
    image_scale: 0.5         # the frames sent as IMAGE, resized
  viewer:                    # the browser view, http://<bind>:8088/ (docs/integrations.md)
    enabled: false
    bind: 127.0.0.1          # 0.0.0.0 to let the OR's other screens open it (no authentication: a closed network only)
    port: 8088
    max_cloud_points: 500000 # the dense cloud sent to browsers is thinned to this

transport:
  domain_id: 0               # ROS_DOMAIN_ID of the OR network's ROS 2 / DDS applications
  namespace: qdslam          # topics /qdslam/camera_pose, /qdslam/dense_cloud, ... (docs/transport.md)
  # Fast DDS XML profile (SHM on this host + UDP restricted to the OR network interface; edit the
  # addresses in the file first): set both or neither. Empty = the built-in setup (SHM + UDPv4 on
  # every interface, or the addresses in `interfaces`).
  profile_file: /usr/local/share/qdslam/profiles/qdslam_profiles.xml
  profile: qdslam_or_network
  loopback_only: false
  status_period_ms: 1000
  dense_update_period_ms: 1000  # the growing dense cloud while exploring (0 = only the final one)

output:
  directory: /var/lib/qdslam  # exit saves; relative save_map / save_cloud paths resolve here
  save_map_on_exit: true
  save_cloud_on_exit: true
  cloud_format: ply

slam:
  log_level: info
  densify:
    matcher: ncc             # `qdslam-plugins` lists the matchers, outlier filters and denoisers found
    # On a 2-core machine at 1280x720 the final cloud comes 21-30 s after the sweep; densifying the
    # keyframes at half size brings that to 4-7 s for twice the error and a third of the points
    # (docs/dense.md, "Image scale"):
    # image_scale: 0.5
  postprocess:
    outlier_filter: fast_sor
    denoiser: fast_mls
