// Post-processing of the quasi-dense cloud (§II-F): statistical outlier removal, then MLS-style
// denoising, each a plugin chosen by name (PostprocessConfig). The kNN graph is computed at most
// once per cloud, only when a selected plugin reads it (PluginDescriptor::uses_neighbour_graph),
// and handed on, restricted to the kept points, from the outlier filter to the denoiser.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/dense/dense_config.hpp"
#include "core/dense/plugin_registry.hpp"

namespace qdslam {

struct PostprocessStats {
  std::string outlier_filter;  // plugin names used
  std::string denoiser;
  std::size_t input_points = 0;
  std::size_t non_finite_removed = 0;  // NaN / inf points dropped before anything else
  std::size_t outliers_removed = 0;
  std::size_t output_points = 0;
  int graph_k = 0;  // neighbours per point of the shared graph; 0 when no stage wanted it
  double graph_ms = 0.0;     // kNN graph of the input
  double outlier_ms = 0.0;   // the outlier filter
  double restrict_ms = 0.0;  // graph of the kept points (restriction, or computed after a graph-free filter)
  double denoise_ms = 0.0;
  double total_ms = 0.0;
  // Tiled post-processing (TiledPostProcessor); the four step times above are then sums over the
  // tiles processed (thread time, not wall time).
  std::size_t tiles = 0;            // tiles holding points
  std::size_t tiles_processed = 0;  // of those, redone in this update (the others were unchanged)
  std::size_t tile_points = 0;      // points the processed tiles read, halos included
  double tiling_ms = 0.0;           // binning and change detection
  double assemble_ms = 0.0;         // the output cloud out of the tiles
};

class PostProcessor {
 public:
  // Creates both plugins; an unknown or broken plugin or a bad parameter throws (ConfigError / Error).
  PostProcessor(const PostprocessConfig& config, PluginRegistry& registry);
  ~PostProcessor();

  // The filtered, denoised cloud (normals re-estimated by the denoiser; colours and scalars of the
  // kept points carried along). Thread-safe, and may run while set_*() swaps a stage. A plugin
  // that throws or breaks its contract gives an Error naming it; `in` is never modified.
  // Clouds smaller than kappa / eta + 1 points get graphs with fewer neighbours (k = size - 1);
  // plugins use what there is.
  PointCloud process(const PointCloud& in, PostprocessStats* stats = nullptr) const;
  // The same, and the index in `in` of every output point (ascending).
  PointCloud process(const PointCloud& in, std::vector<std::uint32_t>& kept_indices,
                     PostprocessStats* stats = nullptr) const;

  // Replace a stage at run time (the server's command topic); "none" turns it off. On error the
  // old stage stays. `params` are the new plugin's own parameters.
  void set_outlier_filter(const std::string& name, const PluginParams& params = {});
  void set_denoiser(const std::string& name, const PluginParams& params = {});
  std::string outlier_filter() const;
  std::string denoiser() const;
  // Changes whenever set_outlier_filter / set_denoiser replaced a stage.
  std::uint64_t version() const;
  // TiledPostProcessor: the fewest points a tile is processed with (else whole neighbouring tiles
  // are added): 2 x (max(kappa, eta) + 1).
  int min_tile_points() const;

 private:
  struct Step;  // one plugin with its description
  std::shared_ptr<const Step> make_step(const std::string& name, PluginKind kind, const PluginParams& params) const;

  PostprocessConfig config_;
  PluginRegistry& registry_;
  mutable std::mutex mutex_;
  std::shared_ptr<const Step> filter_;
  std::shared_ptr<const Step> denoiser_;
  std::uint64_t version_ = 0;
};

// Post-processing in cubic tiles, for the incremental mode: the cloud is cut into cubes of edge
// `tile_edge`; a tile's output is what the PostProcessor makes of the points within `halo` of
// the tile (the tile's own points and its halo), restricted to the tile's own points. SOR and
// MLS are local (a point's result depends on its kNN, within a radius far below the halo), so
// with a halo of at least two kNN radii a point's result is that of the whole-cloud run, with
// two differences: SOR's mean and sigma are those of the tile and its halo rather than of the
// whole cloud (for an evenly sampled surface nearly the same; where density changes, more local),
// and points whose kNN reach beyond the halo see a truncated neighbourhood. A tile with fewer than
// PostProcessor::min_tile_points() points in it and its halo (stray points off the surface, the
// rim of the reconstruction) is read with the points of the neighbouring tiles within a reach of
// it that doubles from two halos up to two tile edges until there are enough, so that stray
// points are judged against the surface around them, not only against each other.
// update() redoes only the tiles whose halo box content changed since the last update (a
// signature over every attribute of the points in it), so after a keyframe only the tiles around
// the changed surface are processed. The result is a function of the input alone, in whatever
// order and in however many updates the input arrived (the tiles' outputs in tile order).
// Thread-safe: updates are serialised.
class TiledPostProcessor {
 public:
  // Throws InputError unless 0 <= halo < tile_edge and both are finite.
  TiledPostProcessor(const PostProcessor& post, double tile_edge, double halo);
  ~TiledPostProcessor();

  // The post-processed cloud. When `interrupt` becomes true, the tiles not yet redone keep their
  // previous output (and are redone by the next update); the result is then partly stale.
  // A plugin error is thrown as by PostProcessor::process (the changed tiles are then all redone
  // by the next update).
  PointCloud update(const PointCloud& in, PostprocessStats* stats = nullptr,
                    const std::atomic<bool>* interrupt = nullptr);
  void reset();  // forget every tile
  double tile_edge() const { return tile_edge_; }
  double halo() const { return halo_; }

 private:
  struct Tile;
  const PostProcessor& post_;
  const double tile_edge_, halo_;
  std::mutex mutex_;
  std::uint64_t post_version_ = 0;
  std::map<std::uint64_t, Tile> tiles_;
};

}  // namespace qdslam
