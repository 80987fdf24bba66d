// The post-processing driver (postprocess.hpp).
#include "core/dense/postprocess.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>

#include "core/base/error.hpp"
#include "core/dense/knn.hpp"

namespace qdslam {

struct PostProcessor::Stage {
  PluginInfo info;
  std::shared_ptr<OutlierFilter> filter;  // exactly one of the two is set
  std::shared_ptr<Denoiser> denoiser;
};

namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The points with keep[i] != 0, with every per-point attribute that is present.
PointCloud select(const PointCloud& in, const std::vector<std::uint8_t>& keep) {
  PointCloud out;
  const std::size_t n = static_cast<std::size_t>(std::count_if(keep.begin(), keep.end(), [](auto k) { return k != 0; }));
  out.points.reserve(n);
  const bool normals = in.normals.size() == in.size(), colors = in.colors.size() == in.size();
  if (normals) out.normals.reserve(n);
  if (colors) out.colors.reserve(n);
  for (const auto& s : in.scalars) {
    out.scalars.push_back({s.name, {}});
    out.scalars.back().values.reserve(n);
  }
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (!keep[i]) continue;
    out.points.push_back(in.points[i]);
    if (normals) out.normals.push_back(in.normals[i]);
    if (colors) out.colors.push_back(in.colors[i]);
    for (std::size_t s = 0; s < in.scalars.size(); ++s)
      if (in.scalars[s].values.size() == in.size()) out.scalars[s].values.push_back(in.scalars[s].values[i]);
  }
  // A scalar of the wrong length cannot be carried along consistently: drop it rather than misalign it.
  std::erase_if(out.scalars, [n](const ScalarField& s) { return s.values.size() != n; });
  return out;
}

// When both stages read the graph it carries a few neighbours more than they need, so that after
// the outlier filter nearly every row still holds eta kept neighbours and only rows next to
// clusters of removed points are searched again (restrict_graph).
constexpr int kSpareNeighbours = 8;

std::string stage_name(const PluginInfo& info) { return std::string(to_string(info.kind)) + " '" + info.name + "'"; }

}  // namespace

PostProcessor::PostProcessor(const PostprocessConfig& config, PluginRegistry& registry)
    : config_(config), registry_(registry) {
  filter_ = make_stage(config_.outlier_filter, PluginKind::kOutlierFilter, config_.outlier_filter_params);
  denoiser_ = make_stage(config_.denoiser, PluginKind::kDenoiser, config_.denoiser_params);
}

PostProcessor::~PostProcessor() = default;

std::shared_ptr<const PostProcessor::Stage> PostProcessor::make_stage(const std::string& name, PluginKind kind,
                                                                      const PluginParams& params) const {
  auto stage = std::make_shared<Stage>();
  stage->info = registry_.info(name, kind);
  if (kind == PluginKind::kOutlierFilter) {
    stage->filter = registry_.create_outlier_filter(name, OutlierFilterSettings{config_.kappa, config_.rho}, params);
  } else {
    stage->denoiser = registry_.create_denoiser(name, DenoiserSettings{config_.eta}, params);
  }
  return stage;
}

void PostProcessor::set_outlier_filter(const std::string& name, const PluginParams& params) {
  auto stage = make_stage(name, PluginKind::kOutlierFilter, params);  // may throw: the old stage stays
  std::lock_guard lock(mutex_);
  filter_ = std::move(stage);
}

void PostProcessor::set_denoiser(const std::string& name, const PluginParams& params) {
  auto stage = make_stage(name, PluginKind::kDenoiser, params);
  std::lock_guard lock(mutex_);
  denoiser_ = std::move(stage);
}

std::string PostProcessor::outlier_filter() const {
  std::lock_guard lock(mutex_);
  return filter_->info.name;
}

std::string PostProcessor::denoiser() const {
  std::lock_guard lock(mutex_);
  return denoiser_->info.name;
}

PointCloud PostProcessor::process(const PointCloud& in, PostprocessStats* stats_out) const {
  const auto t_start = std::chrono::steady_clock::now();
  std::shared_ptr<const Stage> filter, denoiser;
  {
    std::lock_guard lock(mutex_);
    filter = filter_;
    denoiser = denoiser_;
  }
  PostprocessStats stats;
  stats.outlier_filter = filter->info.name;
  stats.denoiser = denoiser->info.name;
  stats.input_points = in.size();

  // Non-finite points carry no geometry: no filter or denoiser can use them.
  std::optional<PointCloud> finite;
  {
    std::vector<std::uint8_t> ok(in.size(), 1);
    std::size_t bad = 0;
    for (std::size_t i = 0; i < in.size(); ++i)
      if (!in.points[i].allFinite()) {
        ok[i] = 0;
        ++bad;
      }
    stats.non_finite_removed = bad;
    if (bad) finite = select(in, ok);
  }
  const PointCloud& cloud = finite ? *finite : in;

  const bool filter_graph = filter->info.uses_neighbour_graph;
  const bool denoise_graph = denoiser->info.uses_neighbour_graph;
  NeighbourGraph graph;
  if (filter_graph) {
    auto t0 = std::chrono::steady_clock::now();
    graph = compute_knn_graph(cloud, denoise_graph ? std::max(config_.kappa, config_.eta) + kSpareNeighbours
                                                   : config_.kappa);
    stats.graph_ms = ms_since(t0);
    stats.graph_k = graph.k;
  }
  auto graph_or_null = [](const NeighbourGraph& g) { return g.k > 0 ? &g : nullptr; };

  std::vector<std::uint8_t> keep;
  auto t0 = std::chrono::steady_clock::now();
  try {
    keep = filter->filter->keep_mask(cloud, graph_or_null(graph));
  } catch (const std::exception& e) {
    throw Error(stage_name(filter->info) + " failed: " + e.what());
  } catch (...) {
    throw Error(stage_name(filter->info) + " failed with an unknown exception");
  }
  stats.outlier_ms = ms_since(t0);
  if (keep.size() != cloud.size()) {
    throw Error(stage_name(filter->info) + " returned " + std::to_string(keep.size()) + " flags for " +
                std::to_string(cloud.size()) + " points");
  }
  const std::size_t kept_count = static_cast<std::size_t>(std::count_if(keep.begin(), keep.end(), [](auto k) { return k != 0; }));
  stats.outliers_removed = cloud.size() - kept_count;
  std::optional<PointCloud> kept_cloud;
  if (kept_count != cloud.size()) kept_cloud = select(cloud, keep);
  const PointCloud& kept = kept_cloud ? *kept_cloud : cloud;

  NeighbourGraph kept_graph;
  if (denoise_graph) {
    t0 = std::chrono::steady_clock::now();
    if (filter_graph) {
      // Rows are ascending, so a denoiser reading the first eta of a longer row gets the same.
      if (kept_count == cloud.size() || graph.k == 0) {
        kept_graph = std::move(graph);
      } else {
        kept_graph = restrict_graph(std::move(graph), keep, kept.points, config_.eta);
      }
    } else {
      kept_graph = compute_knn_graph(kept, config_.eta);
      if (!stats.graph_k) stats.graph_k = kept_graph.k;
    }
    stats.restrict_ms = ms_since(t0);
  }

  PointCloud out;
  t0 = std::chrono::steady_clock::now();
  try {
    out = denoiser->denoiser->denoise(kept, graph_or_null(kept_graph));
  } catch (const std::exception& e) {
    throw Error(stage_name(denoiser->info) + " failed: " + e.what());
  } catch (...) {
    throw Error(stage_name(denoiser->info) + " failed with an unknown exception");
  }
  stats.denoise_ms = ms_since(t0);
  if (out.size() != kept.size()) {
    throw Error(stage_name(denoiser->info) + " returned " + std::to_string(out.size()) + " points for " +
                std::to_string(kept.size()));
  }
  stats.output_points = out.size();
  stats.total_ms = ms_since(t_start);
  if (stats_out) *stats_out = stats;
  return out;
}

}  // namespace qdslam
