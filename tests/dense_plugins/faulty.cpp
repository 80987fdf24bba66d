// A working denoiser that fails on request (param `fail`), for the registry's and the
// post-processor's error paths. With fail = never it moves every point by `shift` along z and
// reports what graph it was given in two scalars: `graph_k` (-1 without a graph) and
// `graph_ok` (1 when every row's distances are those between the cloud's own points).
#include <cmath>
#include <stdexcept>

#include "core/base/error.hpp"
#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

class Faulty final : public Denoiser {
 public:
  Faulty(std::string fail, double shift) : fail_(std::move(fail)), shift_(static_cast<float>(shift)) {}
  PointCloud denoise(const PointCloud& cloud, const NeighbourGraph* graph) const override {
    if (fail_ == "run") throw std::runtime_error("faulty denoiser failed on purpose");
    PointCloud out = cloud;
    for (auto& p : out.points) p.z() += shift_;
    float ok = 1.0f;
    if (graph) {
      if (graph->size() != cloud.size()) ok = 0.0f;
      const std::size_t k = static_cast<std::size_t>(graph->k);
      for (std::size_t i = 0; ok > 0.0f && i < graph->size(); ++i)
        for (std::size_t m = 0; m < k; ++m) {
          const std::uint32_t j = graph->indices[i * k + m];
          if (j >= cloud.size() || j == i ||
              std::abs((cloud.points[i] - cloud.points[j]).norm() - graph->distances[i * k + m]) > 1e-4f)
            ok = 0.0f;
        }
    }
    out.scalars.push_back({"graph_k", std::vector<float>(cloud.size(), graph ? static_cast<float>(graph->k) : -1.0f)});
    out.scalars.push_back({"graph_ok", std::vector<float>(cloud.size(), ok)});
    return out;
  }

 private:
  std::string fail_;
  float shift_;
};

std::vector<PluginParameter> parameters() {
  return {{"fail", "never", "never | create | create_config | run | null"}, {"shift", "0", "z offset"}};
}

std::unique_ptr<Denoiser> create(const DenoiserSettings&, const PluginParams& params) {
  const std::string fail = param_choice(params, "fail", "never", {"never", "create", "create_config", "run", "null"});
  const double shift = param_double(params, "shift", 0.0, -1e6, 1e6);
  if (fail == "create") throw std::runtime_error("faulty factory failed on purpose");
  if (fail == "create_config") throw ConfigError("faulty factory rejects its configuration");
  if (fail == "null") return nullptr;
  return std::make_unique<Faulty>(fail, shift);
}

PluginDescriptor make() {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = "faulty";
  d.kind = PluginKind::kDenoiser;
  d.version = "0.0.1";
  d.description = "test denoiser that fails on request";
  d.parameters = &parameters;
  d.create_denoiser = &create;
  d.uses_neighbour_graph = true;
  return d;
}
const PluginDescriptor kDescriptor = make();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
