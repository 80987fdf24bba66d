// The plugin interfaces of the densifier (DESIGN.md, "Plugins"): patch matchers, outlier filters
// and denoisers live in shared libraries under plugins/, each exporting one extern "C" entry point
// that returns a PluginDescriptor. The registry (plugin_registry.hpp) checks the API version before
// it touches anything else in the descriptor, so a plugin built against another version of this
// header is refused with a clear error instead of crashing.
//
// Plugins are C++ (same compiler and standard library as the host; the API version is bumped
// whenever anything in this file changes layout or meaning).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <span>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.hpp"

namespace qdslam {

// Bump on any change to this header. 2: PluginDescriptor::uses_neighbour_graph.
inline constexpr int kPluginApiVersion = 2;
// Name of the extern "C" function every plugin library exports:
//   extern "C" const qdslam::PluginDescriptor* qdslam_plugin_descriptor();
inline constexpr const char* kPluginEntryPoint = "qdslam_plugin_descriptor";

enum class PluginKind { kMatcher, kOutlierFilter, kDenoiser };
const char* to_string(PluginKind kind);

// Per-plugin parameters from the config (`matcher_params`, ...): name -> value text.
using PluginParams = std::map<std::string, std::string>;

// A parameter a plugin accepts, with its default, as listed by qdslam-plugins.
struct PluginParameter {
  std::string name;
  std::string default_value;
  std::string doc;
};

// ---------------------------------------------------------------------------------------------
// Matchers (§II-D, §II-E): patch similarity between two images, and the best match of a pixel
// along a sampled epipolar segment. Scores are in [-1, 1] (1 = identical patches), so the one
// threshold tau of Table I applies to every matcher.

// The settings every matcher gets from DensifyConfig.
struct MatcherSettings {
  int window = 19;  // N, odd side of the square patch (px)
};

// A matcher prepared for one image pair (precomputed sums, transforms, ...). Used by one thread
// at a time; different pairs run in parallel with their own PairMatcher.
class PairMatcher {
 public:
  virtual ~PairMatcher() = default;
  // Similarity of the patch centred at integer pixel `a` in the first image and `b` in the
  // second. Returns -1 when either patch leaves the image or covers an invalid pixel.
  virtual float score(cv::Point a, cv::Point b) const = 0;
  // Best candidate for pixel `a` among integer positions `candidates` in the second image
  // (e.g. an epipolar segment sampled every pixel). Returns the index of the best candidate and
  // its score; index -1 when no candidate is valid. The default loops over score().
  struct Best {
    int index = -1;
    float score = -1.0f;
    float second_score = -1.0f;  // best score outside a +-2 px neighbourhood of the winner
  };
  virtual Best best_of(cv::Point a, std::span<const cv::Point> candidates) const;
};

class Matcher {
 public:
  virtual ~Matcher() = default;
  // `first`, `second`: CV_8UC1 images; `first_valid`, `second_valid`: CV_8UC1 masks (255 = usable)
  // or empty (all usable). The images outlive the returned object.
  virtual std::unique_ptr<PairMatcher> prepare(const cv::Mat& first, const cv::Mat& first_valid,
                                               const cv::Mat& second, const cv::Mat& second_valid) const = 0;
};

// ---------------------------------------------------------------------------------------------
// Post-processing (§II-F). Both stages may use a k-nearest-neighbour graph computed once by the
// caller (core/dense/knn.hpp) and shared between them, so the 350k-point cloud is searched once.

// k nearest neighbours of every point, ascending distance, the point itself excluded.
struct NeighbourGraph {
  int k = 0;
  std::vector<std::uint32_t> indices;  // size() * k entries, row i = neighbours of point i
  std::vector<float> distances;        // same layout, Euclidean distances
  std::size_t size() const { return k > 0 ? indices.size() / static_cast<std::size_t>(k) : 0; }
};

struct OutlierFilterSettings {
  int kappa = 40;     // neighbours of the statistic
  double rho = 4.0;   // threshold in standard deviations
};

class OutlierFilter {
 public:
  virtual ~OutlierFilter() = default;
  // Returns one flag per point: 1 = keep. `graph` is the cloud's kNN graph with k >= kappa, or
  // nullptr (then the filter searches itself).
  virtual std::vector<std::uint8_t> keep_mask(const PointCloud& cloud, const NeighbourGraph* graph) const = 0;
};

struct DenoiserSettings {
  int eta = 40;  // neighbours of the local plane fit
};

class Denoiser {
 public:
  virtual ~Denoiser() = default;
  // Returns the denoised cloud: same points in the same order (moved onto the local surface),
  // with normals, colours and scalars kept; normals are (re)estimated. `graph` as above, k >= eta,
  // or nullptr.
  virtual PointCloud denoise(const PointCloud& cloud, const NeighbourGraph* graph) const = 0;
};

// ---------------------------------------------------------------------------------------------
// What a plugin library exports. Factories throw ConfigError for a bad parameter (naming it)
// and may throw anything else at run time; the host turns every exception into a clear error.
struct PluginDescriptor {
  int api_version = 0;           // must equal kPluginApiVersion; checked first
  const char* name = nullptr;    // config name, e.g. "ncc"
  PluginKind kind = PluginKind::kMatcher;
  const char* version = nullptr;  // the plugin's own version, e.g. "1.0.0"
  const char* description = nullptr;
  std::vector<PluginParameter> (*parameters)() = nullptr;
  // Exactly the factory of `kind` is set.
  std::unique_ptr<Matcher> (*create_matcher)(const MatcherSettings&, const PluginParams&) = nullptr;
  std::unique_ptr<OutlierFilter> (*create_outlier_filter)(const OutlierFilterSettings&,
                                                          const PluginParams&) = nullptr;
  std::unique_ptr<Denoiser> (*create_denoiser)(const DenoiserSettings&, const PluginParams&) = nullptr;
  // Outlier filters and denoisers: true when the plugin reads the shared NeighbourGraph, so the
  // host computes the graph only when a selected stage wants it (PCL-based plugins search themselves).
  bool uses_neighbour_graph = false;
};

}  // namespace qdslam
