# qdslam default configuration: every key at its default (the paper's Table I). Regenerate with qdslam-config.
log_level: info  # stderr log level — allowed one of {trace, debug, info, warn, error, off}
preprocess:
  specular_max_saturation: 40  # HSV saturation at or below which a bright pixel is specular — allowed [0, 255]
  specular_min_value: 220  # HSV value at or above which a low-saturation pixel is specular — allowed [0, 255]
  specular_dilation_px: 5  # dilation radius of the specular mask (px) — allowed [0, 50]
  monochrome: green_blue  # grey conversion: mean of green and blue (paper) or OpenCV luma — allowed one of {green_blue, bgr_gray}
  fov_mask: true  # mask the endoscope's dark border / circular field of view — allowed true/false
  fov_dark_threshold: 12  # max(B,G,R) below which a pixel is outside the field of view — allowed [0, 254]
  fov_erosion_px: 8  # erosion of the field-of-view mask (px) — allowed [0, 100]
features:
  num_features: 2000  # ORB features per frame — allowed [50, 20000]
  pyramid_levels: 8  # levels of the scale pyramid — allowed [1, 16]
  scale_factor: 1.2  # scale between pyramid levels — allowed [1.01, 2]
  fast_threshold: 20  # initial FAST threshold — allowed [1, 255]
  fast_min_threshold: 7  # FAST threshold for low-contrast cells — allowed [1, 255]
  grid_cell_px: 32  # cell size used to spread keypoints (px) — allowed [8, 256]
densify:
  enabled: true  # densify keyframe pairs — allowed true/false
  alpha_min: 0.05  # alpha_0: minimum baseline / median depth of a pair — allowed [0, 10]
  alpha_max: 0.09  # alpha_1: maximum baseline / median depth of a pair — allowed [0, 10]
  max_neighbours: 3  # pairs per keyframe in the neighbourhood graph — allowed [1, 20]
  window: 19  # N: matching window side (px, odd) — allowed [3, 51]
  tau: 0.3  # tau: minimum matching score — allowed [-1, 1]
  parallax_min_deg: 2.14  # gamma_0: minimum parallax (deg) — allowed [0, 180]
  parallax_max_deg: 90  # gamma_1: maximum parallax (deg) — allowed [0, 180]
  epipolar_band_px: 10  # search margin around the epipolar segment (px) — allowed [0, 100]
  depth_min_factor: 0.5  # near end of the segment, x median depth — allowed [0.01, 1]
  depth_max_factor: 2  # far end of the segment, x median depth — allowed [1, 100]
  propagation_window: 6  # seed neighbourhood in propagation (px) — allowed [1, 25]
  beta: 1.5  # beta: disparity smoothness bound (px) — allowed [0, 20]
  matcher: ncc  # matcher plugin name — allowed any
postprocess:
  outlier_filter: sor  # outlier filter plugin name (none = off) — allowed any
  kappa: 40  # kappa: neighbours of the statistical outlier filter — allowed [1, 1000]
  rho: 4  # rho: outlier threshold in standard deviations — allowed [0, 100]
  denoiser: mls  # denoiser plugin name (none = off) — allowed any
  eta: 40  # eta: neighbours of the MLS plane fit — allowed [3, 1000]
