// Surface coverage: area-uniform samples of the mesh tested against a hash grid of the cloud
// (declared in cloud_eval.hpp).
#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <tuple>
#include <unordered_map>

#include "core/base/error.hpp"
#include "core/eval/cloud_eval.hpp"
#include "core/eval/mesh_distance.hpp"

namespace qdslam {
namespace {

struct Cell {
  std::int64_t x, y, z;
  bool operator==(const Cell& o) const { return x == o.x && y == o.y && z == o.z; }
};

struct CellHash {
  std::size_t operator()(const Cell& c) const {
    // Large odd multipliers spread neighbouring cells over the table (Teschner et al. 2003 style).
    const auto h = static_cast<std::uint64_t>(c.x) * 73856093ULL ^ static_cast<std::uint64_t>(c.y) * 19349663ULL ^
                   static_cast<std::uint64_t>(c.z) * 83492791ULL;
    return static_cast<std::size_t>(h ^ (h >> 29));
  }
};

// The 27 cells around a cell, nearest first (own, faces, edges, corners): covered samples usually
// stop at the first.
constexpr std::array<std::array<std::int64_t, 3>, 27> kNeighbours = [] {
  std::array<std::array<std::int64_t, 3>, 27> out{};
  std::size_t n = 0;
  for (int ring = 0; ring <= 3; ++ring)
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dz = -1; dz <= 1; ++dz)
          if ((dx != 0) + (dy != 0) + (dz != 0) == ring) out[n++] = {dx, dy, dz};
  return out;
}();

// Points bucketed by cells of size d; a ball of radius d around q lies in q's cell and its 26
// neighbours.
class PointGrid {
 public:
  PointGrid(const std::vector<Eigen::Vector3d>& points, double cell) : inv_cell_(1.0 / cell) {
    std::vector<std::pair<Cell, std::uint32_t>> keyed;
    keyed.reserve(points.size());
    for (std::size_t i = 0; i < points.size(); ++i)
      keyed.emplace_back(cell_of(points[i]), static_cast<std::uint32_t>(i));
    std::sort(keyed.begin(), keyed.end(), [](const auto& a, const auto& b) {
      return std::tie(a.first.x, a.first.y, a.first.z) < std::tie(b.first.x, b.first.y, b.first.z);
    });
    sorted_.reserve(points.size());
    ranges_.reserve(points.size());
    for (std::size_t i = 0; i < keyed.size();) {
      std::size_t j = i;
      while (j < keyed.size() && keyed[j].first == keyed[i].first) sorted_.push_back(points[keyed[j++].second]);
      ranges_.emplace(keyed[i].first, std::make_pair(static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)));
      i = j;
    }
  }

  bool any_within(const Eigen::Vector3d& q, double d2) const {
    const Cell c = cell_of(q);
    for (const auto& o : kNeighbours) {
      const auto it = ranges_.find(Cell{c.x + o[0], c.y + o[1], c.z + o[2]});
      if (it == ranges_.end()) continue;
      for (std::uint32_t k = it->second.first; k < it->second.second; ++k)
        if ((sorted_[k] - q).squaredNorm() <= d2) return true;
    }
    return false;
  }

 private:
  Cell cell_of(const Eigen::Vector3d& p) const {
    return {static_cast<std::int64_t>(std::floor(p.x() * inv_cell_)),
            static_cast<std::int64_t>(std::floor(p.y() * inv_cell_)),
            static_cast<std::int64_t>(std::floor(p.z() * inv_cell_))};
  }

  double inv_cell_;
  std::vector<Eigen::Vector3d> sorted_;
  std::unordered_map<Cell, std::pair<std::uint32_t, std::uint32_t>, CellHash> ranges_;
};

// mt19937_64's output sequence is fixed by the standard (unlike the distributions), so samples are
// identical with every compiler and library.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

// The mesh's per-vertex field `name`; InputError when it is absent (saying what it is `needed_for`)
// or has not one value per vertex.
const ScalarField* vertex_field(const TriangleMesh& mesh, const std::string& name, const std::string& needed_for) {
  const ScalarField* f = mesh.scalar(name);
  if (f == nullptr) throw InputError("mesh has no per-vertex scalar field '" + name + "' (" + needed_for + ")");
  if (f->values.size() != mesh.vertices.size())
    throw InputError("mesh scalar field '" + name + "' has " + std::to_string(f->values.size()) + " values for " +
                     std::to_string(mesh.vertices.size()) + " vertices");
  return f;
}

}  // namespace

const ScalarField* mesh_motion_field(const TriangleMesh& mesh) {
  return vertex_field(mesh, kSurfaceMotionField,
                      "how far each vertex moves; needed to evaluate the static surface only");
}

double triangle_motion(const ScalarField& motion, const Eigen::Vector3i& face) {
  double m = 0.0;
  for (int k = 0; k < 3; ++k) m = std::max(m, static_cast<double>(motion.values[static_cast<std::size_t>(face[k])]));
  return m;
}

CoverageResult surface_coverage(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& points,
                                const CoverageOptions& options) {
  if (!(options.distance > 0.0) || !std::isfinite(options.distance))
    throw ConfigError("coverage_distance = " + std::to_string(options.distance) + ": must be > 0");
  if (options.samples == 0) throw ConfigError("coverage_samples = 0: must be >= 1");
  if (options.min_views < 0) throw ConfigError("min_views = " + std::to_string(options.min_views) + ": must be >= 0");
  validate_mesh(mesh);
  if (points.size() >= std::numeric_limits<std::uint32_t>::max()) throw InputError("cloud has too many points");

  const ScalarField* views = nullptr;
  if (options.min_views > 0) {
    views = vertex_field(mesh, "views", "needed for min_views = " + std::to_string(options.min_views));
  }

  const ScalarField* motion = nullptr;
  if (options.max_motion) {
    if (!(*options.max_motion >= 0.0))
      throw ConfigError("max_motion = " + std::to_string(*options.max_motion) + ": must be >= 0 (mesh units)");
    motion = mesh_motion_field(mesh);
  }

  CoverageResult r;
  r.distance = options.distance;
  r.min_views = options.min_views;
  r.max_motion = options.max_motion;
  std::vector<std::size_t> eligible;
  std::vector<double> cumulative;
  auto vertex = [&mesh](const Eigen::Vector3i& f, int k) -> const Eigen::Vector3d& {
    return mesh.vertices[static_cast<std::size_t>(f[k])];
  };
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const Eigen::Vector3i& face = mesh.faces[f];
    const double area = 0.5 * (vertex(face, 1) - vertex(face, 0)).cross(vertex(face, 2) - vertex(face, 0)).norm();
    r.total_area += area;
    if (views != nullptr) {
      bool seen = true;
      for (int k = 0; k < 3; ++k)
        seen = seen && views->values[static_cast<std::size_t>(face[k])] >= static_cast<float>(options.min_views);
      if (!seen) continue;
    }
    if (motion != nullptr && triangle_motion(*motion, face) > *options.max_motion) continue;
    if (!(area > 0.0)) continue;
    r.eligible_area += area;
    eligible.push_back(f);
    cumulative.push_back(r.eligible_area);
  }
  r.eligible_triangles = eligible.size();
  if (eligible.empty()) {
    std::string why = "mesh has no triangle with non-zero area";
    if (options.min_views > 0)
      why = "no mesh triangle has all three vertices seen in at least " + std::to_string(options.min_views) + " views";
    if (motion != nullptr) why += " (among those moving at most " + std::to_string(*options.max_motion) + ")";
    throw InputError(why);
  }

  std::mt19937_64 rng(options.seed);
  std::vector<Eigen::Vector3d> samples(options.samples);
  for (auto& s : samples) {
    const double pick = uniform01(rng) * r.eligible_area;
    const auto it = std::upper_bound(cumulative.begin(), cumulative.end(), pick);
    const std::size_t t = eligible[std::min(static_cast<std::size_t>(it - cumulative.begin()), eligible.size() - 1)];
    const Eigen::Vector3i& face = mesh.faces[t];
    // sqrt on the first variate makes the barycentric mapping area-preserving.
    const double r1 = std::sqrt(uniform01(rng));
    const double r2 = uniform01(rng);
    s = (1.0 - r1) * vertex(face, 0) + r1 * (1.0 - r2) * vertex(face, 1) + r1 * r2 * vertex(face, 2);
  }
  r.samples = samples.size();

  if (!points.empty()) {
    const PointGrid grid(points, options.distance);
    const double d2 = options.distance * options.distance;
    r.covered = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, samples.size(), 1024), std::size_t{0},
        [&](const tbb::blocked_range<std::size_t>& range, std::size_t acc) {
          for (std::size_t i = range.begin(); i != range.end(); ++i) acc += grid.any_within(samples[i], d2) ? 1 : 0;
          return acc;
        },
        [](std::size_t a, std::size_t b) { return a + b; });
  }
  r.fraction = static_cast<double>(r.covered) / static_cast<double>(r.samples);
  return r;
}

void to_json(nlohmann::json& j, const CoverageResult& c) {
  j = nlohmann::json{{"distance", c.distance},
                     {"min_views", c.min_views},
                     {"max_motion", c.max_motion ? nlohmann::json(*c.max_motion) : nlohmann::json()},
                     {"eligible_triangles", c.eligible_triangles},
                     {"eligible_area", c.eligible_area},
                     {"total_area", c.total_area},
                     {"samples", c.samples},
                     {"covered", c.covered},
                     {"fraction", c.fraction}};
}

}  // namespace qdslam
