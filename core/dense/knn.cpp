// Exact kNN graph over a uniform voxel hash (knn.hpp).
//
// Why a grid and not a k-d tree: the clouds are surfaces of fairly even density, so a cell a
// little larger than the typical k-th neighbour distance holds a few dozen points, contiguous
// after sorting by cell, and every point of a cell looks at the same 27 surrounding cells. Each
// query scans only the cells that reach within a tight radius (its predecessor's k-th distance,
// widened), and its row is accepted only when k candidates lie inside a radius that the 27 cells
// provably cover; otherwise the point is searched again over growing shells of cells, so the
// result is always exact.
#include "core/dense/knn.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <sys/mman.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

constexpr std::uint32_t kNoIndex = std::numeric_limits<std::uint32_t>::max();
constexpr int kMaxDim = 1 << 20;  // cells per axis; keeps the linear cell key within 60 bits
// The safe radius is shrunk by this relative amount so that rounding in the cell assignment can
// never make a point outside the searched cells look safely far away.
constexpr float kSafety = 1e-5f;
// Cell edge / median k-th neighbour distance: a little above 1, so that for most points the k-th
// neighbour lies inside the 27 cells around them (on 350k-point surfaces 1.3 is the fastest of 1.0 .. 2.0).
constexpr float kCellPerKth = 1.3f;

// A neighbour candidate packed as (squared distance bits << 32 | index): the bits of a
// non-negative float order like the float, so "closer, then lower index" is one integer compare.
using Candidate = std::uint64_t;
inline Candidate candidate(float d2, std::uint32_t index) {
  return (static_cast<std::uint64_t>(std::bit_cast<std::uint32_t>(d2)) << 32) | index;
}
inline float d2_of(Candidate c) { return std::bit_cast<float>(static_cast<std::uint32_t>(c >> 32)); }
inline std::uint32_t index_of(Candidate c) { return static_cast<std::uint32_t>(c); }

inline float squared_distance(const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
  const float dx = a.x() - b.x(), dy = a.y() - b.y(), dz = a.z() - b.z();
  return dx * dx + dy * dy + dz * dz;
}

class VoxelGrid {
 public:
  VoxelGrid(std::span<const Eigen::Vector3f> points, float cell);

  // Exact k nearest of `q` excluding the point with original index `self`, ascending (distance, then index).
  void search(const Eigen::Vector3f& q, std::uint32_t self, int k, std::vector<Candidate>& scratch,
              std::vector<Candidate>& out) const;
  // Every point's row of the graph (original indices), k <= size() - 1.
  void fill_graph(int k, NeighbourGraph& graph) const;

 private:
  using Coord = std::array<int, 3>;
  Coord coord_of(const Eigen::Vector3f& p) const {
    Coord c;
    for (int a = 0; a < 3; ++a) {
      const int v = static_cast<int>(std::floor((p[a] - origin_[a]) * inv_cell_));
      c[static_cast<std::size_t>(a)] = std::clamp(v, 0, dims_[static_cast<std::size_t>(a)] - 1);
    }
    return c;
  }
  std::uint64_t key_of(const Coord& c) const {
    return static_cast<std::uint64_t>(c[0]) +
           static_cast<std::uint64_t>(dims_[0]) *
               (static_cast<std::uint64_t>(c[1]) + static_cast<std::uint64_t>(dims_[1]) * static_cast<std::uint64_t>(c[2]));
  }
  static std::uint64_t hash(std::uint64_t key) { return (key * 0x9E3779B97F4A7C15ull) >> 20; }
  // Occupied cell id of grid coordinate c, or -1 (also outside the grid).
  std::int64_t find(const Coord& c) const {
    for (int a = 0; a < 3; ++a)
      if (c[static_cast<std::size_t>(a)] < 0 || c[static_cast<std::size_t>(a)] >= dims_[static_cast<std::size_t>(a)])
        return -1;
    const std::uint64_t key = key_of(c);
    for (std::uint64_t slot = hash(key) & mask_;; slot = (slot + 1) & mask_) {
      const std::uint32_t cell = table_cell_[slot];
      if (cell == kNoIndex) return -1;
      if (table_key_[slot] == key) return cell;
    }
  }
  // Distance from q to the nearest face of its own cell (never negative).
  float margin(const Eigen::Vector3f& q, const Coord& c) const {
    float m = cell_;
    for (int a = 0; a < 3; ++a) {
      const float lo = origin_[a] + static_cast<float>(c[static_cast<std::size_t>(a)]) * cell_;
      m = std::min({m, q[a] - lo, lo + cell_ - q[a]});
    }
    return std::max(m, 0.0f);
  }
  float safe_squared(float radius) const {
    const float r = radius * (1.0f - kSafety);
    return r * r;
  }

  float cell_;
  float inv_cell_;
  Eigen::Vector3f origin_;
  Coord dims_{};
  std::vector<Eigen::Vector3f> sorted_points_;
  std::vector<float> sx_, sy_, sz_;  // the same, one array per axis for the inner distance loop
  std::vector<std::uint32_t> sorted_index_;
  std::uint32_t max_cell_points_ = 0;
  std::vector<std::uint32_t> cell_start_;  // occupied cells, points [start[c], start[c+1]) in sorted order
  std::vector<Coord> cell_coord_;
  std::vector<std::uint64_t> table_key_;
  std::vector<std::uint32_t> table_cell_;
  std::uint64_t mask_ = 0;
};

VoxelGrid::VoxelGrid(std::span<const Eigen::Vector3f> points, float cell) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  Eigen::Vector3f hi = -lo;
  for (const auto& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const float extent = (hi - lo).maxCoeff();
  cell_ = std::max(cell, extent / static_cast<float>(kMaxDim - 2));
  if (!(cell_ > 0.0f)) cell_ = 1.0f;
  inv_cell_ = 1.0f / cell_;
  origin_ = lo;
  for (int a = 0; a < 3; ++a)
    dims_[static_cast<std::size_t>(a)] = std::clamp(static_cast<int>(std::floor((hi[a] - lo[a]) * inv_cell_)) + 1, 1, kMaxDim);

  struct Keyed {
    std::uint64_t key;
    std::uint32_t index;
  };
  std::vector<Keyed> keyed(points.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 4096), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) keyed[i] = {key_of(coord_of(points[i])), static_cast<std::uint32_t>(i)};
  });
  tbb::parallel_sort(keyed.begin(), keyed.end(), [](const Keyed& a, const Keyed& b) {
    return a.key < b.key || (a.key == b.key && a.index < b.index);
  });

  sorted_points_.resize(points.size());
  sorted_index_.resize(points.size());
  sx_.resize(points.size());
  sy_.resize(points.size());
  sz_.resize(points.size());
  for (std::size_t j = 0; j < keyed.size(); ++j) {
    sorted_index_[j] = keyed[j].index;
    sorted_points_[j] = points[keyed[j].index];
    sx_[j] = sorted_points_[j].x();
    sy_[j] = sorted_points_[j].y();
    sz_[j] = sorted_points_[j].z();
    if (j == 0 || keyed[j].key != keyed[j - 1].key) {
      cell_start_.push_back(static_cast<std::uint32_t>(j));
      cell_coord_.push_back(coord_of(points[keyed[j].index]));
    }
  }
  cell_start_.push_back(static_cast<std::uint32_t>(points.size()));
  for (std::size_t c = 0; c + 1 < cell_start_.size(); ++c)
    max_cell_points_ = std::max(max_cell_points_, cell_start_[c + 1] - cell_start_[c]);

  std::size_t slots = 16;
  while (slots < 2 * cell_coord_.size()) slots *= 2;
  mask_ = slots - 1;
  table_key_.assign(slots, 0);
  table_cell_.assign(slots, kNoIndex);
  for (std::size_t c = 0; c < cell_coord_.size(); ++c) {
    const std::uint64_t key = key_of(cell_coord_[c]);
    std::uint64_t slot = hash(key) & mask_;
    while (table_cell_[slot] != kNoIndex) slot = (slot + 1) & mask_;
    table_key_[slot] = key;
    table_cell_[slot] = static_cast<std::uint32_t>(c);
  }
}

void VoxelGrid::search(const Eigen::Vector3f& q, std::uint32_t self, int k, std::vector<Candidate>& scratch,
                       std::vector<Candidate>& out) const {
  const Coord c = coord_of(q);
  const float m = margin(q, c);
  const std::size_t kk = static_cast<std::size_t>(k);
  const std::size_t cells = cell_coord_.size();
  scratch.clear();
  auto take_cell = [&](std::int64_t id) {
    if (id < 0) return;
    const std::size_t cid = static_cast<std::size_t>(id);
    for (std::uint32_t j = cell_start_[cid]; j < cell_start_[cid + 1]; ++j)
      if (sorted_index_[j] != self) scratch.push_back(candidate(squared_distance(q, sorted_points_[j]), sorted_index_[j]));
  };
  for (int r = 0;; ++r) {
    // Once a shell would visit far more grid positions than there are occupied cells (a sparse
    // corner of the cloud), scanning every point is cheaper and trivially exact.
    const double shell_volume = std::pow(2.0 * r + 1.0, 3.0);
    if (r > 1 && shell_volume > 8.0 * static_cast<double>(cells)) {
      scratch.clear();
      for (std::size_t j = 0; j < sorted_points_.size(); ++j)
        if (sorted_index_[j] != self) scratch.push_back(candidate(squared_distance(q, sorted_points_[j]), sorted_index_[j]));
      break;
    }
    for (int dz = -r; dz <= r; ++dz) {
      for (int dy = -r; dy <= r; ++dy) {
        const bool face = std::abs(dz) == r || std::abs(dy) == r;
        for (int dx = -r; dx <= r; dx += (face || r == 0) ? 1 : 2 * r) take_cell(find({c[0] + dx, c[1] + dy, c[2] + dz}));
      }
    }
    if (scratch.size() >= kk) {
      std::nth_element(scratch.begin(), scratch.begin() + static_cast<std::ptrdiff_t>(kk - 1), scratch.end());
      scratch.resize(kk);  // what lies beyond the current k-th can never enter the result
      const float kth = d2_of(scratch.back());
      if (kth < safe_squared(static_cast<float>(r) * cell_ + m)) break;
    }
    bool covers_grid = true;
    for (int a = 0; a < 3; ++a) {
      const auto i = static_cast<std::size_t>(a);
      covers_grid = covers_grid && c[i] - r <= 0 && c[i] + r >= dims_[i] - 1;
    }
    if (covers_grid) break;
  }
  std::sort(scratch.begin(), scratch.end());
  if (scratch.size() > kk) scratch.resize(kk);
  out = scratch;
}

// Sizes a large array, asking for transparent huge pages before its memory is first touched:
// faulting the arrays in 4 KiB pages is a sizeable share of building the graph, which otherwise
// only streams through them (advice only; the kernel may ignore it).
template <class T>
void resize_huge(std::vector<T>& v, std::size_t n) {
  if (v.capacity() < n) {
    std::vector<T>().swap(v);
    v.reserve(n);
    constexpr std::uintptr_t kHuge = std::uintptr_t{1} << 21;
    const std::uintptr_t begin = (reinterpret_cast<std::uintptr_t>(v.data()) + kHuge - 1) & ~(kHuge - 1);
    const std::uintptr_t end = (reinterpret_cast<std::uintptr_t>(v.data() + n)) & ~(kHuge - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
  v.resize(n);
}

void VoxelGrid::fill_graph(int k, NeighbourGraph& graph) const {
  const std::size_t kk = static_cast<std::size_t>(k);
  graph.k = k;
  resize_huge(graph.indices, sorted_points_.size() * kk);
  resize_huge(graph.distances, sorted_points_.size() * kk);
  auto write_row = [&](std::uint32_t index, const Candidate* best) {
    std::uint32_t* ind = graph.indices.data() + static_cast<std::size_t>(index) * kk;
    float* dist = graph.distances.data() + static_cast<std::size_t>(index) * kk;
    for (std::size_t m = 0; m < kk; ++m) {
      ind[m] = index_of(best[m]);
      dist[m] = std::sqrt(d2_of(best[m]));
    }
  };
  // One of the 27 cells around the current one: its points and the low corner of its box.
  struct Near {
    std::uint32_t begin, end;
    Eigen::Vector3f lo;
  };
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, cell_coord_.size(), 32), [&](const auto& range) {
    std::vector<Near> near;
    std::vector<Candidate> work, scratch, out;
    std::vector<float> d2(cell_start_.empty() ? 0 : max_cell_points_);
    for (std::size_t cell = range.begin(); cell != range.end(); ++cell) {
      const Coord c = cell_coord_[cell];
      near.clear();
      std::size_t total = 0;
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const Coord nc{c[0] + dx, c[1] + dy, c[2] + dz};
            const std::int64_t id = find(nc);
            if (id < 0) continue;
            const std::size_t cid = static_cast<std::size_t>(id);
            near.push_back({cell_start_[cid], cell_start_[cid + 1],
                            origin_ + cell_ * Eigen::Vector3f(static_cast<float>(nc[0]), static_cast<float>(nc[1]),
                                                              static_cast<float>(nc[2]))});
            total += cell_start_[cid + 1] - cell_start_[cid];
          }
      work.resize(total);
      // Neighbouring points have similar k-th distances: the previous point's (a little more)
      // is a tight first threshold that also skips whole cells. It is only a filter: a row is
      // accepted when at least k candidates lie within a threshold inside the safe radius.
      float previous_kth = std::numeric_limits<float>::max();
      for (std::uint32_t j = cell_start_[cell]; j < cell_start_[cell + 1]; ++j) {
        const Eigen::Vector3f q = sorted_points_[j];
        const std::uint32_t self = sorted_index_[j];
        // Anything at or beyond the safe radius cannot be trusted from these 27 cells.
        const float safe = safe_squared(cell_ + margin(q, c));
        auto gather = [&](float limit) {
          std::size_t count = 0;
          for (const Near& nb : near) {
            const Eigen::Vector3f below = (nb.lo - q).cwiseMax(0.0f);
            const Eigen::Vector3f above = (q - nb.lo - Eigen::Vector3f::Constant(cell_)).cwiseMax(0.0f);
            if ((below + above).squaredNorm() >= limit) continue;
            // Distances first (a loop the compiler vectorises), then a branch-free compaction.
            const std::size_t len = nb.end - nb.begin;
            const float* xs = sx_.data() + nb.begin;
            const float* ys = sy_.data() + nb.begin;
            const float* zs = sz_.data() + nb.begin;
            for (std::size_t m = 0; m < len; ++m) {
              const float dx = q.x() - xs[m], dy = q.y() - ys[m], dz = q.z() - zs[m];
              d2[m] = dx * dx + dy * dy + dz * dz;
            }
            const std::uint32_t* ids = sorted_index_.data() + nb.begin;
            for (std::size_t m = 0; m < len; ++m) {
              work[count] = candidate(d2[m], ids[m]);
              count += (d2[m] < limit) & (ids[m] != self);
            }
          }
          return count;
        };
        const float tight = std::min(safe, 1.21f * previous_kth);
        std::size_t count = gather(tight);
        if (count < kk && tight < safe) count = gather(safe);
        if (count >= kk) {
          std::nth_element(work.begin(), work.begin() + static_cast<std::ptrdiff_t>(kk - 1),
                           work.begin() + static_cast<std::ptrdiff_t>(count));
          std::sort(work.begin(), work.begin() + static_cast<std::ptrdiff_t>(kk));
          write_row(self, work.data());
          previous_kth = d2_of(work[kk - 1]);
        } else {
          search(q, self, k, scratch, out);
          write_row(self, out.data());
          previous_kth = d2_of(out.back());
        }
      }
    }
  });
}

// Cell edge about the typical k-th neighbour distance: sampled with a first grid whose cell
// assumes a surface filling the bounding box (only its speed, never its result, depends on that).
float choose_cell(std::span<const Eigen::Vector3f> points, int k) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  Eigen::Vector3f hi = -lo;
  for (const auto& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const float diag = (hi - lo).norm();
  if (!(diag > 0.0f)) return 1.0f;  // all points coincide
  const float n = static_cast<float>(points.size());
  const float first_guess = diag * std::sqrt(static_cast<float>(k) / n);
  const VoxelGrid coarse(points, first_guess);
  const std::size_t samples = std::min<std::size_t>(points.size(), 256);
  std::vector<float> kth(samples, 0.0f);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, samples, 8), [&](const auto& r) {
    std::vector<Candidate> scratch, out;
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      const std::size_t i = s * points.size() / samples;
      coarse.search(points[i], static_cast<std::uint32_t>(i), k, scratch, out);
      kth[s] = out.empty() ? 0.0f : std::sqrt(d2_of(out.back()));
    }
  });
  std::nth_element(kth.begin(), kth.begin() + static_cast<std::ptrdiff_t>(samples / 2), kth.end());
  const float median = kth[samples / 2];
  return median > 0.0f ? kCellPerKth * median : first_guess;
}

std::size_t check_points(std::span<const Eigen::Vector3f> points) {
  if (points.size() >= kNoIndex) throw InputError("kNN graph: " + std::to_string(points.size()) + " points is too many");
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) throw InputError("kNN graph: point " + std::to_string(i) + " is not finite");
  }
  return points.size();
}

}  // namespace

NeighbourGraph compute_knn_graph(std::span<const Eigen::Vector3f> points, int k) {
  if (k < 1) throw InputError("kNN graph: k = " + std::to_string(k) + " must be at least 1");
  const std::size_t n = check_points(points);
  NeighbourGraph graph;
  if (n < 2) return graph;
  k = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(k), n - 1));
  const VoxelGrid grid(points, choose_cell(points, k));
  grid.fill_graph(k, graph);
  return graph;
}

NeighbourGraph restrict_graph(NeighbourGraph graph, std::span<const std::uint8_t> keep,
                              std::span<const Eigen::Vector3f> kept_points, int k) {
  if (k < 1) throw InputError("kNN graph: k = " + std::to_string(k) + " must be at least 1");
  if (graph.size() != keep.size()) {
    throw InputError("restrict_graph: graph of " + std::to_string(graph.size()) + " points, mask of " +
                     std::to_string(keep.size()));
  }
  std::vector<std::uint32_t> renumber(keep.size(), kNoIndex);
  std::vector<std::uint32_t> kept_old;
  for (std::size_t i = 0; i < keep.size(); ++i) {
    if (!keep[i]) continue;
    renumber[i] = static_cast<std::uint32_t>(kept_old.size());
    kept_old.push_back(static_cast<std::uint32_t>(i));
  }
  if (kept_old.size() != kept_points.size()) {
    throw InputError("restrict_graph: mask keeps " + std::to_string(kept_old.size()) + " points, " +
                     std::to_string(kept_points.size()) + " given");
  }
  NeighbourGraph out;
  if (kept_old.size() < 2) return out;
  k = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(k), kept_old.size() - 1));
  const std::size_t kk = static_cast<std::size_t>(k), gk = static_cast<std::size_t>(graph.k);
  std::vector<std::uint8_t> short_row(kept_old.size(), 1);
  if (kk <= gk) {
    // In place, in row order: row n is written at n * kk <= old * gk, never ahead of what is
    // still to be read, so the (large) arrays are reused instead of allocated and faulted in again.
    out = std::move(graph);
    std::uint32_t* ind = out.indices.data();
    float* dist = out.distances.data();
    for (std::size_t n = 0; n < kept_old.size(); ++n) {
      const std::size_t old = kept_old[n];
      std::size_t taken = 0;
      for (std::size_t m = 0; m < gk && taken < kk; ++m) {
        const std::uint32_t nb = renumber[ind[old * gk + m]];
        if (nb == kNoIndex) continue;
        ind[n * kk + taken] = nb;
        dist[n * kk + taken] = dist[old * gk + m];
        ++taken;
      }
      short_row[n] = taken < kk;
    }
    out.indices.resize(kept_old.size() * kk);
    out.distances.resize(kept_old.size() * kk);
  } else {  // a graph shorter than k: every row is searched again
    out.indices.assign(kept_old.size() * kk, 0);
    out.distances.assign(kept_old.size() * kk, 0.0f);
  }
  out.k = k;
  std::vector<std::uint32_t> redo;
  for (std::size_t n = 0; n < short_row.size(); ++n)
    if (short_row[n]) redo.push_back(static_cast<std::uint32_t>(n));
  if (redo.empty()) return out;
  check_points(kept_points);
  // The complete rows already tell the typical k-th distance: no sampling pass needed.
  std::vector<float> kth;
  for (std::size_t n = 0; n < short_row.size() && kth.size() < 512; n += 1 + short_row.size() / 512)
    if (!short_row[n]) kth.push_back(out.distances[n * kk + kk - 1]);
  float cell = 0.0f;
  if (!kth.empty()) {
    std::nth_element(kth.begin(), kth.begin() + static_cast<std::ptrdiff_t>(kth.size() / 2), kth.end());
    cell = kCellPerKth * kth[kth.size() / 2];
  }
  const VoxelGrid grid(kept_points, cell > 0.0f ? cell : choose_cell(kept_points, k));
  // Many short rows (a graph much shorter than k, or a filter that removed whole regions): the
  // batched pass over all points beats searching row by row.
  if (redo.size() > kept_points.size() / 8) {
    grid.fill_graph(k, out);
    return out;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, redo.size(), 64), [&](const auto& r) {
    std::vector<Candidate> scratch, best;
    for (std::size_t s = r.begin(); s != r.end(); ++s) {
      const std::uint32_t n = redo[s];
      grid.search(kept_points[n], n, k, scratch, best);
      for (std::size_t m = 0; m < kk; ++m) {
        out.indices[n * kk + m] = index_of(best[m]);
        out.distances[n * kk + m] = std::sqrt(d2_of(best[m]));
      }
    }
  });
  return out;
}

}  // namespace qdslam
