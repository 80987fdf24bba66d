// qdslam-eval: accuracy of a SLAM run against ground truth. `traj` compares an estimated
// trajectory with the true one (ATE after Sim3/SE3 alignment, RPE); `cloud` compares a
// reconstructed point cloud with the true surface mesh (optional Horn + ICP alignment,
// point-to-surface distances, coverage), as in the paper's evaluation; `points` compares a cloud
// with sparse reference points; `consistency` checks a cloud without ground truth (held-out views);
// `masks` scores the pre-processing's instrument masks against a data set's true ones.
#include <CLI/CLI.hpp>
#include <iostream>

#include "commands.hpp"
#include "core/base/error.hpp"
#include "core/base/log.hpp"

using namespace qdslam;

// Runs a subcommand; an error that does not name its file already (IoError does) is prefixed with
// the inputs it concerns.
template <class Run>
void with_inputs_named(const std::string& inputs, Run&& run) {
  try {
    run();
  } catch (const IoError&) {
    throw;
  } catch (const Error& e) {
    throw Error(inputs + ": " + e.what());
  }
}

int main(int argc, char** argv) {
  CLI::App app{"qdslam-eval: trajectory and cloud accuracy against ground truth, and without it"};
  app.require_subcommand(1);
  std::string log_level = "warn";
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error or off")->capture_default_str();

  TrajCommand t;
  CLI::App* traj = app.add_subcommand("traj", "ATE and RPE of an estimated trajectory (TUM files)");
  traj->add_option("--gt", t.gt, "ground-truth trajectory, TUM format")->required();
  traj->add_option("--est", t.est, "estimated trajectory, TUM format")->required();
  traj->add_option("--align", t.align, "sim3 (monocular: unknown scale) or se3")
      ->check(CLI::IsMember({"sim3", "se3"}))
      ->capture_default_str();
  traj->add_option("--max-dt", t.max_dt, "largest timestamp difference of an associated pair (s)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  auto* frames = traj->add_option("--rpe-delta", t.rpe_delta, "RPE over pairs N matched poses apart")
                     ->check(CLI::Range(1, 1000000))
                     ->capture_default_str();
  traj->add_option("--rpe-delta-time", t.rpe_delta_time, "RPE over pairs this many seconds apart instead")
      ->check(CLI::PositiveNumber)
      ->excludes(frames);
  traj->add_option("--json", t.json, "write the summary as JSON here");
  traj->add_option("--plot", t.plot, "write a PNG: top view of GT and aligned estimate, ATE over time");

  CloudCommand c;
  CLI::App* cloud = app.add_subcommand("cloud", "distance of a reconstructed cloud to the reference surface, coverage");
  cloud->add_option("--cloud", c.cloud, "reconstructed point cloud (.ply or .pcd)")->required();
  cloud->add_option("--mesh", c.mesh, "reference surface, triangle mesh (.ply)")->required();
  cloud->add_option("--align", c.align, "none (evaluate as given / after the initial transform) or icp (refine a Sim3)")
      ->check(CLI::IsMember({"none", "icp"}))
      ->capture_default_str();
  auto* corr =
      cloud->add_option("--init-correspondences", c.init_correspondences,
                        "initial Sim3 by Horn's method from landmark pairs, lines 'x y z X Y Z' (cloud -> mesh)");
  cloud->add_option("--init-transform", c.init_transform, "initial Sim3 as a 4x4 matrix text file (cloud -> mesh)")
      ->excludes(corr);
  cloud
      ->add_option("--threshold", c.threshold,
                   "inlier distance in mesh units (default: 1 % of the mesh bounding-box diagonal)")
      ->check(CLI::PositiveNumber);
  cloud
      ->add_option("--coverage-distance", c.coverage_distance,
                   "a surface point counts as covered within this distance of the cloud (default: the threshold)")
      ->check(CLI::PositiveNumber);
  cloud
      ->add_option("--min-views", c.min_views,
                   "coverage only over triangles whose vertices were seen in >= N frames (mesh field 'views'); 0 = all")
      ->check(CLI::Range(0, 1000000))
      ->capture_default_str();
  cloud
      ->add_option("--max-surface-motion", c.max_surface_motion,
                   "evaluate the static surface only: leave out the points whose closest surface point moves more "
                   "than this (mesh units, mesh field 'breathing_mm', e.g. 0.01 for the clinical preset's rigid "
                   "tissue), and count coverage over that surface")
      ->check(CLI::NonNegativeNumber);
  cloud->add_option("--max-iterations", c.max_iterations, "ICP passes at most")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  cloud->add_option("--inlier-fraction", c.inlier_fraction, "ICP fits the closest fraction of the pairs")
      ->check(CLI::Range(0.01, 1.0))
      ->capture_default_str();
  cloud->add_flag("--rigid", c.rigid, "ICP without scale (SE3), for metric reconstructions");
  cloud->add_option("--coverage-samples", c.coverage_samples, "surface samples for the coverage")
      ->check(CLI::Range(1, 100000000))
      ->capture_default_str();
  cloud->add_option("--json", c.json, "write the summary as JSON here");
  cloud->add_option("--plot", c.plot, "write a PNG: error histogram with the cumulative curve, 85th percentile");
  cloud->add_option("--aligned-output", c.aligned_output,
                    "write the aligned cloud as PLY, coloured blue (0) to red (>= 85th percentile), field 'error'");

  PointsCommand pc;
  CLI::App* points = app.add_subcommand(
      "points", "distance of sparse reference points (e.g. SfM structure) to a reconstructed cloud, where they overlap");
  points->add_option("--cloud", pc.cloud, "reconstructed point cloud (.ply or .pcd)")->required();
  points->add_option("--points", pc.points, "reference points (.ply or .pcd), e.g. a data set's structure.ply")->required();
  points->add_option("--transform", pc.transform,
                     "Sim3 cloud -> reference as a 4x4 matrix text file (e.g. from qdslam-run's summary.json "
                     "keyframe_ate.alignment.matrix)");
  points->add_option("--poses", pc.poses,
                     "reference camera poses (TUM, T_w_c): distances are also given in % of the points' median depth");
  points
      ->add_option("--overlap-distance", pc.overlap_distance,
                   "a reference point overlaps the cloud within this distance (default: 5 % of the median depth)")
      ->check(CLI::PositiveNumber);
  points->add_option("--json", pc.json, "write the summary as JSON here");

  ConsistencyCommand cc;
  CLI::App* consistency = app.add_subcommand(
      "consistency",
      "held-out-view check without ground truth: agreement of a run's dense cloud with keyframes that did not "
      "create its points, and the field of view it covers");
  consistency->add_option("--map", cc.map, "the run's map file (map.qdmap of a run with densification)")->required();
  consistency->add_option("--cloud", cc.cloud, "the run's dense cloud (dense.ply), with its 'keyframe' property")
      ->required();
  consistency->add_option("--config", cc.config,
                          "the run's configuration file (its densify settings); default: the defaults");
  consistency->add_option("--tolerance", cc.tolerance, "a pixel agrees within this fraction of its depth")
      ->check(CLI::Range(1e-5, 0.5))
      ->capture_default_str();
  consistency->add_flag("--per-keyframe", cc.per_keyframe, "print one row per keyframe");
  consistency->add_option("--masks", cc.masks,
                          "folder of instrument masks, one image per frame in frame order (255 = instrument, e.g. "
                          "qdslam-synth's masks/): also count the points that lie on an instrument");
  consistency->add_option("--json", cc.json, "write the report (with one row per keyframe) as JSON here");

  MasksCommand mc;
  CLI::App* masks = app.add_subcommand(
      "masks",
      "the pre-processing's instrument masks (strict, and grown over thin tips) against a data set's true masks: "
      "the instrument pixels covered and the tissue taken");
  masks->add_option("--dataset", mc.dataset, "the frames (any qdslam-run format)")->required();
  masks->add_option("--masks", mc.masks,
                    "folder of true instrument masks, one image per frame in frame order (255 = instrument); "
                    "default: DATASET/masks when it exists (qdslam-synth --clinical writes it)");
  masks->add_option("--config", mc.config, "configuration file (its preprocess settings); default: the defaults");
  masks->add_option("--every", mc.every, "score every N-th frame")->check(CLI::Range(1, 100000))->capture_default_str();
  masks
      ->add_option("--margin", mc.margin_px,
                   "a masked pixel within this distance (px) of a true one is not counted as taken tissue")
      ->check(CLI::Range(0, 200))
      ->capture_default_str();
  masks->add_flag("--per-frame", mc.per_frame, "print one line per frame");
  masks->add_option("--json", mc.json, "write the report (with one row per frame) as JSON here");

  CLI11_PARSE(app, argc, argv);
  try {
    set_log_level(log_level);
    if (traj->parsed()) {
      with_inputs_named("estimate '" + t.est + "' vs ground truth '" + t.gt + "'", [&] { run_traj(t); });
    } else if (consistency->parsed()) {
      with_inputs_named("cloud '" + cc.cloud + "' vs map '" + cc.map + "'", [&] { run_consistency(cc); });
    } else if (masks->parsed()) {
      with_inputs_named("data set '" + mc.dataset + "'", [&] { run_masks(mc); });
    } else if (points->parsed()) {
      with_inputs_named("cloud '" + pc.cloud + "' vs points '" + pc.points + "'", [&] { run_points(pc); });
    } else {
      with_inputs_named("cloud '" + c.cloud + "' vs mesh '" + c.mesh + "'", [&] { run_cloud(c); });
    }
  } catch (const Error& e) {
    std::cerr << "qdslam-eval: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
