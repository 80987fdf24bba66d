// A working outlier filter that fails on request (param `fail`), for the post-processor's error
// paths. With fail = never it keeps the points with z <= max_z; `wrong_size` returns a mask of
// the wrong length, `run` throws.
#include <limits>
#include <stdexcept>

#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

class FaultyFilter final : public OutlierFilter {
 public:
  FaultyFilter(std::string fail, double max_z) : fail_(std::move(fail)), max_z_(max_z) {}
  std::vector<std::uint8_t> keep_mask(const PointCloud& cloud, const NeighbourGraph*) const override {
    if (fail_ == "run") throw std::runtime_error("faulty filter failed on purpose");
    if (fail_ == "wrong_size") return std::vector<std::uint8_t>(cloud.size() + 1, 1);
    std::vector<std::uint8_t> keep(cloud.size());
    for (std::size_t i = 0; i < cloud.size(); ++i) keep[i] = cloud.points[i].z() <= max_z_ ? 1 : 0;
    return keep;
  }

 private:
  std::string fail_;
  double max_z_;
};

std::vector<PluginParameter> parameters() {
  return {{"fail", "never", "never | run | wrong_size"}, {"max_z", "1e30", "keep points with z <= max_z"}};
}

std::unique_ptr<OutlierFilter> create(const OutlierFilterSettings&, const PluginParams& params) {
  return std::make_unique<FaultyFilter>(param_choice(params, "fail", "never", {"never", "run", "wrong_size"}),
                                        param_double(params, "max_z", 1e30, -1e30, 1e30));
}

PluginDescriptor make() {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = "faulty_filter";
  d.kind = PluginKind::kOutlierFilter;
  d.version = "0.0.1";
  d.description = "test outlier filter that fails on request";
  d.parameters = &parameters;
  d.create_outlier_filter = &create;
  d.uses_neighbour_graph = false;
  return d;
}
const PluginDescriptor kDescriptor = make();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
