// The "fast_mls" denoiser: the paper's MLS step (§II-F) — a local plane fitted to each point's
// eta nearest neighbours, the point projected orthogonally onto it — on the kNN graph the
// post-processor shares with the outlier filter, in parallel. The plane is a weighted PCA
// (Gaussian weights over the neighbour distances, h = the eta-th neighbour's distance, or
// uniform like PCL's order-1 MLS); its normal is the new point normal, turned to agree with the
// input normal when the cloud has one. PCL's MovingLeastSquares fits the same plane per point but
// searches a radius itself: on 350k points (2 cores) it takes about ten times as long as this step,
// and about three times as long as this step plus the shared graph.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "core/dense/knn.hpp"
#include "core/dense/plugin_params.hpp"

namespace {

using namespace qdslam;

constexpr const char* kName = "fast_mls";

class FastMls final : public Denoiser {
 public:
  FastMls(const DenoiserSettings& s, bool gaussian) : settings_(s), gaussian_(gaussian) {}

  PointCloud denoise(const PointCloud& cloud, const NeighbourGraph* graph) const override {
    PointCloud out = cloud;
    const std::size_t n = cloud.size();
    if (n < 3) return out;  // no plane through fewer than three points
    const int k_wanted = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(settings_.eta), n - 1));
    NeighbourGraph own;
    if (!graph || graph->k < k_wanted || graph->size() != n) {
      own = compute_knn_graph(cloud, k_wanted);
      graph = &own;
    }
    const std::size_t k = static_cast<std::size_t>(k_wanted), row = static_cast<std::size_t>(graph->k);
    const bool had_normals = cloud.normals.size() == n;
    out.normals.assign(n, Eigen::Vector3f::Zero());

    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const auto& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::uint32_t* nb = graph->indices.data() + i * row;
        const float* dist = graph->distances.data() + i * row;
        // Coordinates relative to the point itself keep the sums well conditioned far from the origin.
        const Eigen::Vector3d p = cloud.points[i].cast<double>();
        const double h = dist[k - 1];
        const double inv_h2 = gaussian_ && h > 0.0 ? 1.0 / (h * h) : 0.0;
        double w_sum = 1.0;  // the point itself, weight exp(0)
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (std::size_t m = 0; m < k; ++m) {
          const double w = std::exp(-static_cast<double>(dist[m]) * dist[m] * inv_h2);
          mean += w * (cloud.points[nb[m]].cast<double>() - p);
          w_sum += w;
        }
        mean /= w_sum;
        Eigen::Matrix3d cov = mean * mean.transpose();  // the point itself: (0 - mean)(0 - mean)^T
        for (std::size_t m = 0; m < k; ++m) {
          const double w = std::exp(-static_cast<double>(dist[m]) * dist[m] * inv_h2);
          const Eigen::Vector3d d = cloud.points[nb[m]].cast<double>() - p - mean;
          cov += w * d * d.transpose();
        }
        if (!(cov.trace() > 0.0)) {  // all neighbours on the point: nothing to fit
          if (had_normals) out.normals[i] = cloud.normals[i];
          continue;
        }
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(cov);
        Eigen::Vector3d normal = eig.eigenvectors().col(0);  // smallest eigenvalue first
        // Orthogonal projection of the point (the origin here) onto the plane through the mean.
        const Eigen::Vector3d moved = p + normal.dot(mean) * normal;
        if (had_normals && normal.dot(cloud.normals[i].cast<double>()) < 0.0) normal = -normal;
        out.points[i] = moved.cast<float>();
        out.normals[i] = normal.cast<float>();
      }
    });
    return out;
  }

 private:
  DenoiserSettings settings_;
  bool gaussian_;
};

std::vector<PluginParameter> parameters() {
  return {{"weighting", "gaussian",
           "neighbour weights of the plane fit: gaussian (exp(-d^2/h^2), h = distance of the eta-th neighbour) or "
           "uniform (PCL's order-1 MLS)"}};
}

std::unique_ptr<Denoiser> create(const DenoiserSettings& settings, const PluginParams& params) {
  check_param_keys(kName, params, parameters());
  const std::string w = param_choice(params, "weighting", "gaussian", {"gaussian", "uniform"});
  return std::make_unique<FastMls>(settings, w == "gaussian");
}

const PluginDescriptor kDescriptor = [] {
  PluginDescriptor d;
  d.api_version = kPluginApiVersion;
  d.name = kName;
  d.kind = PluginKind::kDenoiser;
  d.version = "1.0.0";
  d.description =
      "MLS plane fit: weighted PCA plane over the eta nearest neighbours, orthogonal projection, normals out; "
      "uses the shared kNN graph, parallel";
  d.parameters = &parameters;
  d.create_denoiser = &create;
  d.uses_neighbour_graph = true;
  return d;
}();

}  // namespace

QDSLAM_PLUGIN_EXPORT const qdslam::PluginDescriptor* qdslam_plugin_descriptor() { return &kDescriptor; }
