// The "sor" outlier filter: PCL's StatisticalOutlierRemoval (§II-F, Rusu et al.), as the paper
// used it: a point goes when its mean distance to its kappa nearest neighbours exceeds the mean
// of that statistic over the cloud plus rho standard deviations. PCL searches its own k-d tree,
// so the shared graph is not used. Single-threaded (PCL's implementation is).
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/point_types.h>

#include <algorithm>

#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

constexpr const char* kName = "sor";

class PclSor final : public OutlierFilter {
 public:
  explicit PclSor(const OutlierFilterSettings& s) : settings_(s) {}

  std::vector<std::uint8_t> keep_mask(const PointCloud& cloud, const NeighbourGraph*) const override {
    const std::size_t n = cloud.size();
    std::vector<std::uint8_t> keep(n, 1);
    if (n < 2) return keep;
    auto input = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    input->resize(n);
    for (std::size_t i = 0; i < n; ++i) (*input)[i].getVector3fMap() = cloud.points[i];
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
    sor.setInputCloud(input);
    // PCL reads past its neighbour list when the cloud has fewer than kappa + 1 points.
    sor.setMeanK(static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(settings_.kappa), n - 1)));
    sor.setStddevMulThresh(settings_.rho);
    pcl::Indices kept;
    sor.filter(kept);
    std::fill(keep.begin(), keep.end(), 0);
    for (const auto i : kept) keep[static_cast<std::size_t>(i)] = 1;
    return keep;
  }

 private:
  OutlierFilterSettings settings_;
};

std::vector<PluginParameter> parameters() { return {}; }

std::unique_ptr<OutlierFilter> create(const OutlierFilterSettings& settings, const PluginParams& params) {
  check_param_keys(kName, params, parameters());
  return std::make_unique<PclSor>(settings);
}

const PluginDescriptor kDescriptor = [] {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = kName;
  d.kind = PluginKind::kOutlierFilter;
  d.version = "1.0.0";
  d.description =
      "PCL StatisticalOutlierRemoval: mean distance to the kappa nearest neighbours > mean + rho sigma is an "
      "outlier (the paper's implementation; single-threaded)";
  d.parameters = &parameters;
  d.create_outlier_filter = &create;
  d.uses_neighbour_graph = false;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
