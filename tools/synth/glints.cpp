// The seeded field of glint sites on the tissue.
#include "tools/synth/glints.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/base/error.hpp"
#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

// Micro-normals spread uniformly over a cone of this half angle around the surface normal:
// wide enough that, whatever the viewing angle, some sites face the camera.
constexpr double kTiltMaxDeg = 32.0;
constexpr float kFlashExponent = 150.0f;  // cos^150 is 1/2 at 5.5 degrees
constexpr float kFlashMinCos = 0.974f;    // beyond 13 degrees the flash is below 2 %

}  // namespace

GlintField::GlintField(const Scene& scene, const TissueTexture& texture, std::uint64_t seed, double density_per_cm2) {
  if (!(density_per_cm2 > 0.0)) throw ConfigError("--sparkles density must be positive");
  const auto& blocks = scene.blocks();
  sites_.resize(blocks.size());
  const int cells_x = scene.grid_nx() - 1, cells_y = scene.grid_ny() - 1;
  std::vector<int> block_of_cell(static_cast<std::size_t>(cells_x) * static_cast<std::size_t>(cells_y), -1);
  for (std::size_t b = 0; b < blocks.size(); ++b) {
    for (int j = blocks[b].cell_j0; j < blocks[b].cell_j1; ++j)
      for (int i = blocks[b].cell_i0; i < blocks[b].cell_i1; ++i)
        block_of_cell[static_cast<std::size_t>(j) * static_cast<std::size_t>(cells_x) + static_cast<std::size_t>(i)] =
            static_cast<int>(b);
  }
  // One candidate per cell of a jittered grid (even spacing without visible regularity).
  const double cell = 10.0 / std::sqrt(density_per_cm2);
  const int nx = static_cast<int>(std::floor((scene.x_max() - scene.x_min()) / cell));
  const int ny = static_cast<int>(std::floor((scene.y_max() - scene.y_min()) / cell));
  const double cos_max = std::cos(kTiltMaxDeg * std::numbers::pi / 180.0);
  for (int gj = 0; gj < ny; ++gj) {
    for (int gi = 0; gi < nx; ++gi) {
      SplitMix rng(hash_combine(hash_combine(seed, 0x611e7), static_cast<std::uint64_t>(gj) * 1000003u + static_cast<std::uint64_t>(gi)));
      const double x = scene.x_min() + (gi + rng.uniform()) * cell;
      const double y = scene.y_min() + (gj + rng.uniform()) * cell;
      TextureSample t;
      texture.lookup(static_cast<float>(x), static_cast<float>(y), 0.0f, t);
      // Wet tissue glistens; dry-looking fat much less.
      const double wet = std::clamp((t.specular - 0.45) / 0.45, 0.0, 1.0);
      if (rng.uniform() >= wet) continue;
      const int ci = std::clamp(static_cast<int>((x - scene.x_min()) / scene.spacing()), 0, cells_x - 1);
      const int cj = std::clamp(static_cast<int>((y - scene.y_min()) / scene.spacing()), 0, cells_y - 1);
      const int b = block_of_cell[static_cast<std::size_t>(cj) * static_cast<std::size_t>(cells_x) + static_cast<std::size_t>(ci)];
      if (b < 0) continue;
      const Eigen::Vector3d n = scene.normal(x, y);
      const Eigen::Vector3d u = n.unitOrthogonal(), v = n.cross(u);
      const double ct = 1.0 - rng.uniform() * (1.0 - cos_max), st = std::sqrt(1.0 - ct * ct);
      const double az = rng.uniform(0.0, 2.0 * std::numbers::pi);
      GlintSite s;
      s.p = Eigen::Vector3d(x, y, scene.height(x, y)).cast<float>();
      s.m = (ct * n + st * (std::cos(az) * u + std::sin(az) * v)).normalized().cast<float>();
      s.breath = (scene.wall_weight(x, y) * n).cast<float>();
      s.brightness = static_cast<float>(rng.uniform(0.35, 1.0));
      s.sigma_px = static_cast<float>(rng.uniform(0.45, 0.95));
      sites_[static_cast<std::size_t>(b)].push_back(s);
      ++count_;
    }
  }
}

float GlintField::flash(const GlintSite& s, const Eigen::Vector3f& l) {
  const float c = s.m.dot(l);
  if (!(c > kFlashMinCos)) return 0.0f;
  return s.brightness * std::exp(kFlashExponent * std::log(c));
}

}  // namespace qdslam::synth
