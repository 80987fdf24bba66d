// Post-processing of the quasi-dense cloud (§II-F): statistical outlier removal, then MLS-style
// denoising, each a plugin chosen by name (PostprocessConfig). The kNN graph is computed at most
// once per cloud, only when a selected plugin reads it (PluginDescriptor::uses_neighbour_graph),
// and handed on, restricted to the kept points, from the outlier filter to the denoiser.
#pragma once

#include <memory>
#include <mutex>
#include <string>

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

  // Replace a stage at run time (the server's command topic); "none" turns it off. On error the
  // old stage stays. `params` are the new plugin's own parameters.
  void set_outlier_filter(const std::string& name, const PluginParams& params = {});
  void set_denoiser(const std::string& name, const PluginParams& params = {});
  std::string outlier_filter() const;
  std::string denoiser() const;

 private:
  struct Stage;
  std::shared_ptr<const Stage> make_stage(const std::string& name, PluginKind kind, const PluginParams& params) const;

  PostprocessConfig config_;
  PluginRegistry& registry_;
  mutable std::mutex mutex_;
  std::shared_ptr<const Stage> filter_;
  std::shared_ptr<const Stage> denoiser_;
};

}  // namespace qdslam
