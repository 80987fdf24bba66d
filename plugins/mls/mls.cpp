// The "mls" denoiser: PCL's MovingLeastSquares (§II-F, Alexa et al.), as the paper used it.
// The paper describes a local plane fitted to each point's neighbours and the point projected
// orthogonally onto it; that is PCL's MLS with polynomial order 1 (order < 2: no polynomial, the
// point goes onto the PCA plane of its radius neighbourhood), our default. Its timing remark
// ("computing normal for each point and polynomial fitting", 1 min) suggests PCL's default order 2
// was run: `order: 2` reproduces that. PCL searches a radius, not eta neighbours: the radius is
// chosen so that a typical point has eta neighbours (median eta-th neighbour distance, from the
// shared graph when there is one, else from a sample), unless `radius` sets it.
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/mls.h>

#include <algorithm>
#include <thread>

#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

constexpr const char* kName = "mls";

class PclMls final : public Denoiser {
 public:
  PclMls(const DenoiserSettings& s, int order, double radius, int threads)
      : settings_(s), order_(order), radius_(radius), threads_(threads) {}

  PointCloud denoise(const PointCloud& cloud, const NeighbourGraph* graph) const override {
    PointCloud out = cloud;
    const std::size_t n = cloud.size();
    if (n < 3) return out;
    auto input = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    input->resize(n);
    for (std::size_t i = 0; i < n; ++i) (*input)[i].getVector3fMap() = cloud.points[i];
    auto tree = std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
    tree->setInputCloud(input);
    const double radius = radius_ > 0.0 ? radius_ : typical_radius(*input, *tree, graph);
    if (!(radius > 0.0)) return out;  // every point coincides with its neighbours

    pcl::MovingLeastSquares<pcl::PointXYZ, pcl::PointNormal> mls;
    mls.setInputCloud(input);
    mls.setSearchMethod(tree);
    mls.setSearchRadius(radius);
    mls.setPolynomialOrder(order_);
    mls.setComputeNormals(true);
    mls.setNumberOfThreads(static_cast<unsigned>(threads_ > 0 ? threads_ : std::max(1u, std::thread::hardware_concurrency())));
    pcl::PointCloud<pcl::PointNormal> result;
    mls.process(result);

    // PCL returns the points it could fit, grouped by thread: put them back in input order.
    // Points with fewer than 3 neighbours in the radius stay where they were.
    const bool had_normals = cloud.normals.size() == n;
    out.normals.assign(n, Eigen::Vector3f::Zero());
    if (had_normals) out.normals = cloud.normals;
    const auto& from = mls.getCorrespondingIndices()->indices;
    for (std::size_t m = 0; m < result.size() && m < from.size(); ++m) {
      const std::size_t i = static_cast<std::size_t>(from[m]);
      out.points[i] = result[m].getVector3fMap();
      Eigen::Vector3f normal = result[m].getNormalVector3fMap();
      if (had_normals && normal.dot(cloud.normals[i]) < 0.0f) normal = -normal;
      out.normals[i] = normal;
    }
    return out;
  }

 private:
  // Median distance of the eta-th neighbour: a ball of that radius holds about eta neighbours.
  double typical_radius(const pcl::PointCloud<pcl::PointXYZ>& input, pcl::search::KdTree<pcl::PointXYZ>& tree,
                        const NeighbourGraph* graph) const {
    const std::size_t n = input.size();
    const int eta = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(settings_.eta), n - 1));
    const std::size_t samples = std::min<std::size_t>(n, 2000);
    std::vector<float> kth;
    kth.reserve(samples);
    pcl::Indices nn;
    std::vector<float> d2;
    for (std::size_t s = 0; s < samples; ++s) {
      const std::size_t i = s * n / samples;
      if (graph && graph->size() == n && graph->k >= eta) {
        kth.push_back(graph->distances[i * static_cast<std::size_t>(graph->k) + static_cast<std::size_t>(eta - 1)]);
      } else if (tree.nearestKSearch(static_cast<pcl::index_t>(i), eta + 1, nn, d2) == eta + 1) {
        kth.push_back(std::sqrt(d2.back()));  // the point itself is among the eta + 1
      }
    }
    if (kth.empty()) return 0.0;
    std::nth_element(kth.begin(), kth.begin() + static_cast<std::ptrdiff_t>(kth.size() / 2), kth.end());
    return kth[kth.size() / 2];
  }

  DenoiserSettings settings_;
  int order_;
  double radius_;
  int threads_;
};

std::vector<PluginParameter> parameters() {
  return {
      {"order", "1", "polynomial order: 0 or 1 = plane fit + orthogonal projection (the paper's text), 2 = PCL's "
                     "default polynomial surface, [0, 4]"},
      {"radius", "0", "search radius in cloud units; 0 = chosen so that a typical point has eta neighbours"},
      {"threads", "0", "OpenMP threads of PCL's MLS; 0 = all cores"},
  };
}

std::unique_ptr<Denoiser> create(const DenoiserSettings& settings, const PluginParams& params) {
  check_param_keys(kName, params, parameters());
  return std::make_unique<PclMls>(settings, param_int(params, "order", 1, 0, 4),
                                  param_double(params, "radius", 0.0, 0.0, 1e9), param_int(params, "threads", 0, 0, 256));
}

const PluginDescriptor kDescriptor = [] {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = kName;
  d.kind = PluginKind::kDenoiser;
  d.version = "1.0.0";
  d.description =
      "PCL MovingLeastSquares (the paper's implementation): local plane (order 1) or polynomial fit in a radius "
      "holding about eta neighbours, projection, normals out";
  d.parameters = &parameters;
  d.create_denoiser = &create;
  d.uses_neighbour_graph = false;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
