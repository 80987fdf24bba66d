// The "fast_sor" outlier filter: statistical outlier removal (§II-F, Rusu et al.) computed from
// the kNN graph the post-processor shares with the denoiser, in parallel. A point goes when its
// mean distance to its kappa nearest neighbours exceeds mean + rho * sigma of that statistic over
// the whole cloud. The arithmetic follows PCL's StatisticalOutlierRemoval step by step (float
// distances summed in double, the same variance formula, "keep when <= threshold"), so on the
// same input both give the same mask up to ties in the neighbour order.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "core/dense/knn.hpp"
#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

constexpr const char* kName = "fast_sor";

class FastSor final : public OutlierFilter {
 public:
  explicit FastSor(const OutlierFilterSettings& s) : settings_(s) {}

  std::vector<std::uint8_t> keep_mask(const PointCloud& cloud, const NeighbourGraph* graph) const override {
    const std::size_t n = cloud.size();
    std::vector<std::uint8_t> keep(n, 1);
    if (n < 2) return keep;  // no statistic without neighbours
    const int k_wanted = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(settings_.kappa), n - 1));
    NeighbourGraph own;
    if (!graph || graph->k < k_wanted || graph->size() != n) {
      own = compute_knn_graph(cloud, k_wanted);
      graph = &own;
    }
    const std::size_t k = static_cast<std::size_t>(k_wanted), row = static_cast<std::size_t>(graph->k);

    std::vector<float> mean_distance(n);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const float* d = graph->distances.data() + i * row;
        double sum = 0.0;
        for (std::size_t m = 0; m < k; ++m) sum += d[m];
        mean_distance[i] = static_cast<float>(sum / static_cast<double>(k));
      }
    });
    // Serial, in index order, with PCL's float square: the threshold must come out bit for bit.
    double sum = 0.0, sq_sum = 0.0;
    for (const float d : mean_distance) {
      sum += d;
      sq_sum += d * d;
    }
    const double count = static_cast<double>(n);
    const double mean = sum / count;
    const double variance = (sq_sum - sum * sum / count) / (count - 1.0);
    const double threshold = mean + settings_.rho * std::sqrt(variance);
    for (std::size_t i = 0; i < n; ++i) keep[i] = mean_distance[i] <= threshold ? 1 : 0;
    return keep;
  }

 private:
  OutlierFilterSettings settings_;
};

std::vector<PluginParameter> parameters() { return {}; }

std::unique_ptr<OutlierFilter> create(const OutlierFilterSettings& settings, const PluginParams& params) {
  check_param_keys(kName, params, parameters());
  return std::make_unique<FastSor>(settings);
}

const PluginDescriptor kDescriptor = [] {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = kName;
  d.kind = PluginKind::kOutlierFilter;
  d.version = "1.0.0";
  d.description =
      "statistical outlier removal (mean distance to the kappa nearest neighbours > mean + rho sigma) from the "
      "shared kNN graph, parallel; same mask as PCL's (sor)";
  d.parameters = &parameters;
  d.create_outlier_filter = &create;
  d.uses_neighbour_graph = true;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
