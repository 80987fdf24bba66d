// Wet-tissue glistening: hundreds of tiny view-dependent sparkles on top of the broad wet
// highlights. The tissue carries a field of glint sites (droplets and wet micro-facets), each
// a surface point with its own micro-normal tilted away from the surface normal; with the
// light at the camera tip a site flashes when its micro-normal points at the camera, so the
// sparkles are fixed on the tissue but which of them are lit changes with the viewpoint.
// A lit site is far brighter than the sensor's range and blooms into a 1-3 pixel spot.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "tools/synth/scene.hpp"
#include "tools/synth/texture.hpp"

namespace qdslam::synth {

struct GlintSite {
  Eigen::Vector3f p;       // world position at rest
  Eigen::Vector3f m;       // unit micro-normal
  Eigen::Vector3f breath;  // displacement per mm of breathing (wall weight x normal)
  float brightness;        // (0, 1]
  float sigma_px;          // bloom radius, pixels
};

class GlintField {
 public:
  // density: sites per cm^2 of tissue (projected on the floor), scaled by the tissue's
  // wetness.
  GlintField(const Scene& scene, const TissueTexture& texture, std::uint64_t seed, double density_per_cm2);

  // The sites on mesh block b (Scene::blocks() index), for culling with the rasteriser.
  const std::vector<GlintSite>& block_sites(int b) const { return sites_[static_cast<std::size_t>(b)]; }
  std::size_t size() const { return count_; }

  // Intensity of a site's flash, (0, 1], for the unit vector l from it towards the camera;
  // 0 when it does not flash. Half of the peak at about 6 degrees off the mirror direction.
  static float flash(const GlintSite& s, const Eigen::Vector3f& l);

 private:
  std::vector<std::vector<GlintSite>> sites_;
  std::size_t count_ = 0;
};

}  // namespace qdslam::synth
