# qdslam effective configuration
log_level: info  # stderr log level — allowed one of {trace, debug, info, warn, error, off}
preprocess:
  specular_max_saturation: 40  # HSV saturation at or below which a bright pixel is specular — allowed [0, 255]
  specular_min_value: 220  # HSV value at or above which a low-saturation pixel is specular — allowed [0, 255]
  specular_dilation_px: 5  # dilation radius of the specular mask for features (px) — allowed [0, 50]
  dense_specular_dilation_px: 2  # dilation radius of the specular mask for densification: a sparkle's halo (px; broad highlights get 4x) — allowed [0, 50]
  monochrome: green_blue  # grey conversion: mean of green and blue (paper) or OpenCV luma — allowed one of {green_blue, bgr_gray}
  instrument_mask: true  # mask surgical instruments (large metallic grey regions) out of features and densification — allowed true/false
  instrument_max_saturation: 15  # HSV saturation at or below which a pixel that is neither dark nor specular may be an instrument — allowed [0, 255]
  instrument_min_area: 0.01  # smallest grey region, as a fraction of the frame, taken for an instrument — allowed [0, 1]
  instrument_dilation_px: 3  # growth of the instrument mask (px): its blended rim — allowed [0, 50]
  instrument_grow_saturation: 45  # HSV saturation at or below which pixels connected to an instrument region join it in densification's mask (thin jaws and tips; <= instrument_max_saturation: off) — allowed [0, 255]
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
  max_detection_width: 960  # wider frames are detected on a pyramid whose finest level is downscaled to this width (px; 0 = full resolution) — allowed [0, 100000]
  clahe_clip: 2  # contrast-limited histogram equalisation of a downscaled detection image (frames wider than max_detection_width): its clip limit (0 = off) — allowed [0, 40]
  clahe_max_contrast: 0.15  # frames detected at full resolution are equalised too when their relative contrast in view (standard deviation / mean grey level: smoke, haze) is below this (0 = never) — allowed [0, 10]
  parallel_levels: true  # detect and describe the pyramid's levels in parallel (the same features; sooner when a core is free) — allowed true/false
tracking:
  init_min_matches: 100  # matches needed to attempt two-view initialisation — allowed [8, 5000]
  init_min_parallax_deg: 1  # median parallax required to accept an initial map (deg) — allowed [0, 30]
  init_min_points: 60  # triangulated points required to accept an initial map — allowed [8, 5000]
  init_max_reference_age: 30  # frames before the initialisation reference is replaced — allowed [1, 10000]
  init_search_radius_px: 100  # initialisation matching window (px) — allowed [5, 1000]
  search_radius_px: 15  # projection-guided search radius (px at level 0) — allowed [1, 200]
  min_tracked: 30  # inliers below which tracking is LOST — allowed [6, 1000]
  local_keyframes: 20  # covisible keyframes forming the local map — allowed [1, 200]
  keyframe_max_gap: 20  # insert a keyframe at least every N frames — allowed [1, 1000]
  keyframe_max_baseline_ratio: 0.02  # insert a keyframe once the baseline to the reference keyframe exceeds this x its median depth (0 = off) — allowed [0, 1]
  keyframe_min_gap: 2  # frames between keyframes at least — allowed [0, 1000]
  keyframe_tracked_ratio: 0.9  # insert a keyframe when tracked landmarks fall below this fraction of the reference keyframe's — allowed [0.1, 1]
  keyframe_comfort_tracked: 400  # tracked landmarks at which keyframes follow keyframe_lost_ratio instead of the reference's ratio and the baseline (0 = never) — allowed [0, 100000]
  keyframe_lost_ratio: 0.7  # while comfortable, insert a keyframe when tracked landmarks fall below this fraction of the most tracked since the last one — allowed [0.1, 1]
  keyframe_min_tracked: 15  # tracked landmarks a new keyframe needs — allowed [6, 1000]
  reloc_candidates: 5  # keyframes tried by relocalisation per frame — allowed [1, 100]
  reloc_min_inliers: 30  # PnP inliers needed to relocalise — allowed [6, 1000]
  new_map_after_s: 1  # seconds lost before a new map is started (the lost one is kept and merged when recognised); -1 = never — allowed [-1, 1e+06]
  vocabulary: shipped  # bag-of-words vocabulary relocalisation ranks keyframes with: shipped, a .qdvoc file, or empty (thumbnail similarity) — allowed any
  ransac_seed: 42  # seed of every RANSAC in tracking (determinism) — allowed any
  localization_only: false  # track a loaded map without adding keyframes — allowed true/false
mapping:
  triangulation_neighbours: 15  # covisible keyframes used to triangulate new landmarks — allowed [1, 100]
  fusion_neighbours: 15  # keyframes whose landmarks are fused with a new keyframe's — allowed [1, 100]
  min_baseline_ratio: 0.01  # minimum baseline / median depth of a triangulation pair — allowed [0, 1]
  min_parallax_deg: 1  # minimum parallax of a new landmark (deg) — allowed [0, 45]
  max_descriptor_distance: 50  # Hamming distance for new landmark matches — allowed [1, 256]
  triangulation_ratio: 0.6  # best / second-best Hamming distance of a new landmark match — allowed [0.1, 1]
  ba_iterations: 10  # local bundle adjustment iterations (0 = off) — allowed [0, 200]
  ba_window_keyframes: 20  # covisible keyframes optimised by local BA (0 = all) — allowed [0, 1000]
  ba_window_min_weight: 15  # shared landmarks for a keyframe to join the local BA window — allowed [1, 10000]
  ba_function_tolerance: 1e-04  # local bundle adjustment stops once a step lowers the cost by less than this fraction of it (Ceres' default: 1e-6) — allowed [0, 0.1]
  ba_solver: schur  # local bundle adjustment solver — allowed one of {schur, ceres}
  culling_min_found_ratio: 0.25  # found / visible ratio below which recent landmarks go — allowed [0, 1]
  redundant_keyframe_ratio: 0.9  # fraction of a keyframe's landmarks seen by 3 others that makes it redundant (1 = never cull) — allowed [0.5, 1]
  queue_capacity: 1  # keyframe requests queued for local mapping — allowed [1, 64]
  thread_nice: 0  # nice increment of the local mapping thread in threaded runs (0 = tracking's priority; higher: tracking gets the cores first when they are short) — allowed [0, 19]
  atlas_maps: 8  # inactive maps kept for merging when tracking starts a new one — allowed [0, 1000]
  self_calibration:
    focal: true  # estimate the focal length (fx and fy, ratio kept) — allowed true/false
    principal_point: false  # estimate the principal point — allowed true/false
    k1: true  # estimate the radial distortion k1 — allowed true/false
    k2: false  # estimate the radial distortion k2 — allowed true/false
    max_focal_sigma: 0.005  # largest standard deviation of a refined focal length (fraction of it) — allowed [1e-05, 0.5]
    max_principal_point_sigma_px: 2  # largest standard deviation of a refined principal point (px) — allowed [0.01, 100]
    max_distortion_sigma: 0.01  # largest standard deviation of a refined k1 or k2 — allowed [1e-05, 1]
    min_significance: 5  # standard deviations by which an estimate must differ from the given value to replace it — allowed [0, 100]
    min_keyframes: 10  # keyframes a map needs before intrinsics are estimated from it — allowed [3, 100000]
    max_passes: 4  # qdslam-run --refine-calibration: SLAM passes at most — allowed [1, 20]
    min_focal_change: 0.01  # a pass changing the focal length less than this fraction ends the passes — allowed [0, 0.5]
    max_distortion_change: 0.005  # ... and k1, k2 less than this — allowed [0, 1]
    iterations: 50  # bundle adjustment iterations of an estimate — allowed [1, 1000]
loop:
  enabled: true  # detect and close loops (place recognition with tracking.vocabulary) — allowed true/false
  min_keyframe_gap: 20  # keyframe ids between a keyframe and a loop candidate at least — allowed [1, 100000]
  exclude_covisible_weight: 15  # keyframes sharing this many landmarks with the new one are not loop candidates — allowed [1, 10000]
  min_map_keyframes: 12  # keyframes a map needs before loops are searched — allowed [3, 100000]
  candidates: 3  # place-recognition candidates verified per keyframe — allowed [1, 50]
  min_bow_matches: 20  # descriptor matches with a candidate before a Sim3 is estimated — allowed [3, 10000]
  ransac_iterations: 200  # Sim3 RANSAC hypotheses per candidate — allowed [1, 100000]
  min_sim3_inliers: 20  # inliers a Sim3 hypothesis needs — allowed [3, 10000]
  min_loop_matches: 40  # landmark matches a verified loop needs after the guided search — allowed [3, 10000]
  pose_graph_iterations: 20  # essential-graph optimisation iterations — allowed [0, 1000]
  pose_graph_covisibility: 100  # shared landmarks for a covisibility edge to join the essential graph — allowed [1, 100000]
  global_ba_iterations: 30  # global bundle adjustment iterations after a loop (0 = off) — allowed [0, 1000]
  background_global_ba: true  # threaded runs: the global BA after a loop or a merge runs in the background on a copy of the map — allowed true/false
  global_ba_nice: 10  # nice increment of the background global BA's thread — allowed [0, 19]
  ransac_seed: 7  # seed of the Sim3 RANSAC (determinism) — allowed any
  merge_maps: true  # merge an inactive map of the atlas into the active one when its place is recognised — allowed true/false
densify:
  enabled: true  # densify keyframe pairs — allowed true/false
  alpha_min: 0.05  # alpha_0: minimum baseline / median depth of a pair — allowed [0, 10]
  alpha_max: 0.09  # alpha_1: maximum baseline / median depth of a pair — allowed [0, 10]
  max_neighbours: 3  # pairs per keyframe in the neighbourhood graph — allowed [1, 20]
  reference_spacing: 0  # leave keyframes out of the graph that are closer than this (baseline / median depth) to an earlier graph keyframe looking the same way (0 = use every keyframe) — allowed [0, 1]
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
  matcher_params: {}  # matcher plugin parameters, key: value (qdslam-plugins lists them)
  threads: 1  # background densification threads (a TBB arena of their own) — allowed [1, 64]
  background_nice: 10  # nice increment of the background threads (0 = tracking's priority) — allowed [0, 19]
  update_max_age_ms: 2000  # while pairs wait, the growing cloud is still post-processed (and published) once its last update is this old (ms; 0 = only when no pair waits) — allowed [0, 600000]
  voxel_footprints: 2  # fused voxel edge in pixel footprints at the median depth — allowed [0.25, 20]
  image_scale: 1  # densify the keyframe images resized by this factor (1 = full size; 0.5: pairs ~4x faster, ~1/4 the points; the pixel parameters above apply to the resized images) — allowed [0.1, 1]
  match_level: -1  # coarse to fine: feature search and propagation on this level of the image pyramid (each level halves the size; window, band, beta and propagation_window are pixels of the level), the sub-pixel refinement at full size (refine_window, fill_radius_px: full-size pixels); depth maps and fusion on the level (0 = all at full size; -1 = by the frame width: up to 640 px at full size, wider frames on the coarsest level at least 320 px wide, e.g. 1280x720 and 1920x1080 on level 2) — allowed [-1, 3]
  speculative: true  # with nothing settled to do, densify pairs whose keyframes held still for one snapshot (redone if they move) — allowed true/false
  subpixel_refine: true  # refine every match with a window warped to the local surface plane — allowed true/false
  refine_window: 13  # window side of that refinement (px, odd) — allowed [3, 51]
  refine_stride: 2  # the refinement samples every n-th window row (column) across the epipolar line (1 = all) — allowed [1, 8]
  max_disparity_std_px: 0.2  # texture test: largest noise-predicted disparity error along the epipolar line (px) a window may have — allowed [0, 100]
  consistency_sigmas: 0.35  # fusion: a neighbouring keyframe's depth agrees with a point within this many standard deviations of their difference (predicted from each pair's geometry, scaled by the noise each keyframe shows); 0 = use consistency_relative — allowed [0, 20]
  consistency_relative: 0.0035  # fusion with consistency_sigmas 0: a neighbouring keyframe's depth agrees with a point within this fraction of its depth — allowed [0.001, 0.5]
  max_sigma_ratio: 2  # fusion: a keyframe's points whose relative standard deviation exceeds this many times the median of its points' are dropped (0 = none) — allowed [0, 100]
  consistency_min_agreeing: 3  # fusion: neighbouring keyframes that must agree with a point where at least that many observe it — allowed [1, 10]
  fill_holes: true  # interpolate holes (no texture, highlights) that measured surface encloses; their points are marked 'interpolated' — allowed true/false
  fill_radius_px: 96  # hole filling: support is looked for within this distance of a hole (px) — allowed [8, 400]
  fill_min_sectors: 6  # hole filling: directions of 8 around a hole that must hold support — allowed [1, 8]
  fill_max_residual: 0.0035  # hole filling: largest weighted RMS relative depth residual of the support to its fitted surface — allowed [0, 0.1]
postprocess:
  outlier_filter: fast_sor  # outlier filter plugin name (none = off) — allowed any
  kappa: 40  # kappa: neighbours of the statistical outlier filter — allowed [1, 1000]
  rho: 4  # rho: outlier threshold in standard deviations — allowed [0, 100]
  denoiser: fast_mls  # denoiser plugin name (none = off) — allowed any
  eta: 40  # eta: neighbours of the MLS plane fit — allowed [3, 1000]
  outlier_filter_params: {}  # outlier filter plugin parameters, key: value (qdslam-plugins lists them)
  denoiser_params: {}  # denoiser plugin parameters, key: value (qdslam-plugins lists them)
  tile_voxels: 144  # incremental post-processing: tile edge in fused voxel edges (0 = whole cloud) — allowed [0, 1e+06]
  halo_voxels: 10  # incremental post-processing: halo around a tile in fused voxel edges — allowed [0, 1e+06]
