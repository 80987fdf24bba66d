// The post-processing driver (postprocess.hpp).
#include "core/dense/postprocess.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <optional>

#include "core/base/error.hpp"
#include "core/base/stage_clock.hpp"
#include "core/dense/knn.hpp"

namespace qdslam {

struct PostProcessor::Step {
  PluginInfo info;
  std::shared_ptr<OutlierFilter> filter;  // exactly one of the two is set
  std::shared_ptr<Denoiser> denoiser;
};

namespace {

// The points with keep[i] != 0, with every per-point attribute that is present.
PointCloud select(const PointCloud& in, const std::vector<std::uint8_t>& keep) {
  PointCloud out;
  const std::size_t n = static_cast<std::size_t>(std::count_if(keep.begin(), keep.end(), [](auto k) { return k != 0; }));
  out.points.reserve(n);
  const bool normals = in.normals.size() == in.size(), colors = in.colors.size() == in.size();
  if (normals) out.normals.reserve(n);
  if (colors) out.colors.reserve(n);
  for (const auto& s : in.scalars) {
    out.scalars.push_back({s.name, {}});
    out.scalars.back().values.reserve(n);
  }
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (!keep[i]) continue;
    out.points.push_back(in.points[i]);
    if (normals) out.normals.push_back(in.normals[i]);
    if (colors) out.colors.push_back(in.colors[i]);
    for (std::size_t s = 0; s < in.scalars.size(); ++s)
      if (in.scalars[s].values.size() == in.size()) out.scalars[s].values.push_back(in.scalars[s].values[i]);
  }
  // A scalar of the wrong length cannot be carried along consistently: drop it rather than misalign it.
  std::erase_if(out.scalars, [n](const ScalarField& s) { return s.values.size() != n; });
  return out;
}

// When both stages read the graph it carries a few neighbours more than they need, so that after
// the outlier filter nearly every row still holds eta kept neighbours and only rows next to
// clusters of removed points are searched again (restrict_graph).
constexpr int kSpareNeighbours = 8;

std::string stage_name(const PluginInfo& info) { return std::string(to_string(info.kind)) + " '" + info.name + "'"; }

}  // namespace

PostProcessor::PostProcessor(const PostprocessConfig& config, PluginRegistry& registry)
    : config_(config), registry_(registry) {
  filter_ = make_step(config_.outlier_filter, PluginKind::kOutlierFilter, config_.outlier_filter_params);
  denoiser_ = make_step(config_.denoiser, PluginKind::kDenoiser, config_.denoiser_params);
}

PostProcessor::~PostProcessor() = default;

std::shared_ptr<const PostProcessor::Step> PostProcessor::make_step(const std::string& name, PluginKind kind,
                                                                    const PluginParams& params) const {
  auto stage = std::make_shared<Step>();
  stage->info = registry_.info(name, kind);
  if (kind == PluginKind::kOutlierFilter) {
    stage->filter = registry_.create_outlier_filter(name, OutlierFilterSettings{config_.kappa, config_.rho}, params);
  } else {
    stage->denoiser = registry_.create_denoiser(name, DenoiserSettings{config_.eta}, params);
  }
  return stage;
}

void PostProcessor::set_outlier_filter(const std::string& name, const PluginParams& params) {
  auto stage = make_step(name, PluginKind::kOutlierFilter, params);  // may throw: the old stage stays
  std::lock_guard lock(mutex_);
  filter_ = std::move(stage);
  ++version_;
}

void PostProcessor::set_denoiser(const std::string& name, const PluginParams& params) {
  auto stage = make_step(name, PluginKind::kDenoiser, params);
  std::lock_guard lock(mutex_);
  denoiser_ = std::move(stage);
  ++version_;
}

int PostProcessor::min_tile_points() const {
  // Enough points for the outlier statistic to describe a surface rather than a stray cluster.
  return 2 * (std::max(config_.kappa, config_.eta) + 1);
}

std::uint64_t PostProcessor::version() const {
  std::lock_guard lock(mutex_);
  return version_;
}

std::string PostProcessor::outlier_filter() const {
  std::lock_guard lock(mutex_);
  return filter_->info.name;
}

std::string PostProcessor::denoiser() const {
  std::lock_guard lock(mutex_);
  return denoiser_->info.name;
}

PointCloud PostProcessor::process(const PointCloud& in, PostprocessStats* stats_out) const {
  std::vector<std::uint32_t> kept;
  return process(in, kept, stats_out);
}

PointCloud PostProcessor::process(const PointCloud& in, std::vector<std::uint32_t>& kept_indices,
                                  PostprocessStats* stats_out) const {
  const auto t_start = std::chrono::steady_clock::now();
  std::shared_ptr<const Step> filter, denoiser;
  {
    std::lock_guard lock(mutex_);
    filter = filter_;
    denoiser = denoiser_;
  }
  PostprocessStats stats;
  stats.outlier_filter = filter->info.name;
  stats.denoiser = denoiser->info.name;
  stats.input_points = in.size();

  // Non-finite points carry no geometry: no filter or denoiser can use them.
  std::optional<PointCloud> finite;
  std::vector<std::uint32_t> finite_index;  // index in `in` of each finite point, when some were not
  {
    std::vector<std::uint8_t> ok(in.size(), 1);
    std::size_t bad = 0;
    for (std::size_t i = 0; i < in.size(); ++i)
      if (!in.points[i].allFinite()) {
        ok[i] = 0;
        ++bad;
      }
    stats.non_finite_removed = bad;
    if (bad) {
      finite = select(in, ok);
      for (std::size_t i = 0; i < in.size(); ++i)
        if (ok[i]) finite_index.push_back(static_cast<std::uint32_t>(i));
    }
  }
  const PointCloud& cloud = finite ? *finite : in;

  const bool filter_graph = filter->info.uses_neighbour_graph;
  const bool denoise_graph = denoiser->info.uses_neighbour_graph;
  NeighbourGraph graph;
  if (filter_graph) {
    auto t0 = std::chrono::steady_clock::now();
    graph = compute_knn_graph(cloud, denoise_graph ? std::max(config_.kappa, config_.eta) + kSpareNeighbours
                                                   : config_.kappa);
    stats.graph_ms = ms_since(t0);
    stats.graph_k = graph.k;
  }
  auto graph_or_null = [](const NeighbourGraph& g) { return g.k > 0 ? &g : nullptr; };

  std::vector<std::uint8_t> keep;
  auto t0 = std::chrono::steady_clock::now();
  try {
    keep = filter->filter->keep_mask(cloud, graph_or_null(graph));
  } catch (const std::exception& e) {
    throw Error(stage_name(filter->info) + " failed: " + e.what());
  } catch (...) {
    throw Error(stage_name(filter->info) + " failed with an unknown exception");
  }
  stats.outlier_ms = ms_since(t0);
  if (keep.size() != cloud.size()) {
    throw Error(stage_name(filter->info) + " returned " + std::to_string(keep.size()) + " flags for " +
                std::to_string(cloud.size()) + " points");
  }
  const std::size_t kept_count = static_cast<std::size_t>(std::count_if(keep.begin(), keep.end(), [](auto k) { return k != 0; }));
  stats.outliers_removed = cloud.size() - kept_count;
  std::optional<PointCloud> kept_cloud;
  if (kept_count != cloud.size()) kept_cloud = select(cloud, keep);
  const PointCloud& kept = kept_cloud ? *kept_cloud : cloud;

  NeighbourGraph kept_graph;
  if (denoise_graph) {
    t0 = std::chrono::steady_clock::now();
    if (filter_graph) {
      // Rows are ascending, so a denoiser reading the first eta of a longer row gets the same.
      if (kept_count == cloud.size() || graph.k == 0) {
        kept_graph = std::move(graph);
      } else {
        kept_graph = restrict_graph(std::move(graph), keep, kept.points, config_.eta);
      }
    } else {
      kept_graph = compute_knn_graph(kept, config_.eta);
      if (!stats.graph_k) stats.graph_k = kept_graph.k;
    }
    stats.restrict_ms = ms_since(t0);
  }

  PointCloud out;
  t0 = std::chrono::steady_clock::now();
  try {
    out = denoiser->denoiser->denoise(kept, graph_or_null(kept_graph));
  } catch (const std::exception& e) {
    throw Error(stage_name(denoiser->info) + " failed: " + e.what());
  } catch (...) {
    throw Error(stage_name(denoiser->info) + " failed with an unknown exception");
  }
  stats.denoise_ms = ms_since(t0);
  if (out.size() != kept.size()) {
    throw Error(stage_name(denoiser->info) + " returned " + std::to_string(out.size()) + " points for " +
                std::to_string(kept.size()));
  }
  stats.output_points = out.size();
  kept_indices.clear();
  kept_indices.reserve(out.size());
  for (std::size_t i = 0; i < cloud.size(); ++i)
    if (keep[i]) kept_indices.push_back(finite_index.empty() ? static_cast<std::uint32_t>(i) : finite_index[i]);
  stats.total_ms = ms_since(t_start);
  if (stats_out) *stats_out = stats;
  return out;
}

// ---------------------------------------------------------------------------------------------
// TiledPostProcessor

namespace {

// Tile coordinates are packed into 21 bits each around this offset (as the fusion voxels).
constexpr std::int64_t kTileOffset = 1 << 20;

std::uint64_t tile_key(std::int64_t x, std::int64_t y, std::int64_t z) {
  auto c = [](std::int64_t v) {
    return static_cast<std::uint64_t>(std::clamp<std::int64_t>(v + kTileOffset, 0, (std::int64_t{1} << 21) - 1));
  };
  return (c(x) << 42) | (c(y) << 21) | c(z);
}

std::uint64_t mix(std::uint64_t h, std::uint64_t v) {
  // splitmix64 of the running value xor the word: order-dependent within a point.
  std::uint64_t z = h ^ (v + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2));
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

std::array<std::int64_t, 3> tile_coords(std::uint64_t key) {
  constexpr std::uint64_t mask = (std::uint64_t{1} << 21) - 1;
  return {static_cast<std::int64_t>((key >> 42) & mask) - kTileOffset,
          static_cast<std::int64_t>((key >> 21) & mask) - kTileOffset,
          static_cast<std::int64_t>(key & mask) - kTileOffset};
}

std::uint64_t float_bits(float f) { return std::bit_cast<std::uint32_t>(f); }

}  // namespace

struct TiledPostProcessor::Tile {
  std::uint64_t signature = 0;  // of the points in the tile and its halo
  std::uint64_t count = 0;
  std::size_t own_points = 0;  // input points in the tile itself
  PointCloud out;              // the processed own points
};

TiledPostProcessor::TiledPostProcessor(const PostProcessor& post, double tile_edge, double halo)
    : post_(post), tile_edge_(tile_edge), halo_(halo) {
  if (!(tile_edge > 0.0) || !std::isfinite(tile_edge))
    throw InputError("TiledPostProcessor: tile edge " + std::to_string(tile_edge) + " must be positive and finite");
  if (!(halo >= 0.0) || !(halo < tile_edge))
    throw InputError("TiledPostProcessor: halo " + std::to_string(halo) + " must lie in [0, tile edge " +
                     std::to_string(tile_edge) + ")");
  post_version_ = post_.version();
}

TiledPostProcessor::~TiledPostProcessor() = default;

void TiledPostProcessor::reset() {
  std::lock_guard lock(mutex_);
  tiles_.clear();
}

PointCloud TiledPostProcessor::update(const PointCloud& in, PostprocessStats* stats_out,
                                      const std::atomic<bool>* interrupt) {
  std::lock_guard lock(mutex_);
  const auto t_start = std::chrono::steady_clock::now();
  PostprocessStats stats;
  stats.outlier_filter = post_.outlier_filter();
  stats.denoiser = post_.denoiser();
  stats.input_points = in.size();
  if (const std::uint64_t v = post_.version(); v != post_version_) {
    tiles_.clear();  // another plugin: every tile is stale
    post_version_ = v;
  }
  const std::size_t n = in.size();
  const bool normals = in.normals.size() == n, colors = in.colors.size() == n;
  std::vector<const ScalarField*> scalars;
  for (const auto& f : in.scalars)
    if (f.values.size() == n) scalars.push_back(&f);

  // 1. Per point: its own tile and a hash of everything the post-processing may read or carry.
  //    Memberships (tile key, point index, own): the point's tile and every tile whose halo holds it.
  const double inv = 1.0 / tile_edge_;
  std::vector<std::uint64_t> hash(n, 0);
  std::vector<std::uint8_t> member_count(n, 0);
  std::vector<std::array<std::uint64_t, 8>> member_keys(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 8192), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const Eigen::Vector3f& p = in.points[i];
      if (!p.allFinite()) continue;
      std::uint64_t h = mix(0, float_bits(p.x()));
      h = mix(h, float_bits(p.y()));
      h = mix(h, float_bits(p.z()));
      if (normals)
        for (int a = 0; a < 3; ++a) h = mix(h, float_bits(in.normals[i][a]));
      if (colors)
        h = mix(h, (std::uint64_t{in.colors[i][0]} << 16) | (std::uint64_t{in.colors[i][1]} << 8) | in.colors[i][2]);
      for (const ScalarField* f : scalars) h = mix(h, float_bits(f->values[i]));
      hash[i] = h;
      std::array<std::int64_t, 3> c{};
      std::array<int, 3> lo{}, hi{};
      for (int a = 0; a < 3; ++a) {
        const double u = static_cast<double>(p[a]) * inv;
        const double f = std::floor(u);
        c[static_cast<std::size_t>(a)] = static_cast<std::int64_t>(f);
        lo[static_cast<std::size_t>(a)] = (u - f) * tile_edge_ < halo_ ? -1 : 0;
        hi[static_cast<std::size_t>(a)] = (f + 1.0 - u) * tile_edge_ < halo_ ? 1 : 0;
      }
      std::uint8_t m = 0;
      member_keys[i][m++] = tile_key(c[0], c[1], c[2]);  // own tile first
      for (int dx = lo[0]; dx <= hi[0]; ++dx)
        for (int dy = lo[1]; dy <= hi[1]; ++dy)
          for (int dz = lo[2]; dz <= hi[2]; ++dz)
            if (dx || dy || dz) member_keys[i][m++] = tile_key(c[0] + dx, c[1] + dy, c[2] + dz);
      member_count[i] = m;
    }
  });
  struct Member {
    std::uint64_t key;
    std::uint32_t index;
    bool own;
  };
  std::vector<Member> members;
  {
    std::size_t total = 0;
    for (std::size_t i = 0; i < n; ++i) total += member_count[i];
    members.reserve(total);
    for (std::size_t i = 0; i < n; ++i)
      for (std::uint8_t m = 0; m < member_count[i]; ++m)
        members.push_back({member_keys[i][m], static_cast<std::uint32_t>(i), m == 0});
    member_keys = {};
    for (std::size_t i = 0; i < n; ++i)
      if (member_count[i] == 0) ++stats.non_finite_removed;
  }
  tbb::parallel_sort(members.begin(), members.end(), [](const Member& a, const Member& b) {
    return a.key < b.key || (a.key == b.key && a.index < b.index);
  });

  // 2. Tiles whose content changed (or are new); tiles without own points go.
  struct Segment {
    std::size_t begin, end;       // range in `members`
    std::uint64_t own_signature;  // of the tile's own points
    std::size_t own;
  };
  std::map<std::uint64_t, Segment> segments;
  for (std::size_t b = 0; b < members.size();) {
    std::size_t e = b;
    Segment sg{b, b, 0, 0};
    for (; e < members.size() && members[e].key == members[b].key; ++e)
      if (members[e].own) {
        sg.own_signature += hash[members[e].index];
        ++sg.own;
      }
    sg.end = e;
    segments.emplace(members[b].key, sg);
    b = e;
  }
  struct Work {
    std::uint64_t key;
    std::vector<std::pair<std::uint32_t, bool>> points;  // (index in `in`, own), ascending index
    std::uint64_t signature, count;
    std::size_t own;
  };
  const int min_points = post_.min_tile_points();
  // Calls fn(tile key, segment) for the tiles with points in the cube of `ring` tiles around `key`.
  const auto for_each_around = [&segments](std::uint64_t key, int ring, const auto& fn) {
    const auto c = tile_coords(key);
    for (int dx = -ring; dx <= ring; ++dx)
      for (int dy = -ring; dy <= ring; ++dy)
        for (int dz = -ring; dz <= ring; ++dz) {
          const std::uint64_t k = tile_key(c[0] + dx, c[1] + dy, c[2] + dz);
          if (const auto it = segments.find(k); it != segments.end()) fn(k, it->second);
        }
  };
  std::vector<Work> work;
  std::map<std::uint64_t, Tile> next;
  for (const auto& [key, sg] : segments) {
    if (sg.own == 0) continue;
    ++stats.tiles;
    std::uint64_t sig = 0;
    for (std::size_t m = sg.begin; m < sg.end; ++m)
      sig += hash[members[m].index] * (members[m].own ? 3 : 1) + (members[m].own ? 1 : 0);
    std::uint64_t count = sg.end - sg.begin;
    // Too few points around for the outlier statistic (a tile of stray points above the surface
    // would only be compared with itself): the tile is read with the nearest points of its
    // neighbouring tiles, those within `reach` of the tile's box, the reach doubling from two halos
    // up to two tile edges (the two rings of neighbouring tiles), so that its points are judged
    // against the surface nearby without reading whole neighbouring tiles (a lone corner of the
    // surface in a large tile would otherwise read most of the cloud).
    double reach = 0.0;
    int ring = 0;
    if (static_cast<int>(count) < min_points) {
      const auto c = tile_coords(key);
      const Eigen::Vector3d lo(static_cast<double>(c[0]) * tile_edge_, static_cast<double>(c[1]) * tile_edge_,
                               static_cast<double>(c[2]) * tile_edge_);
      const Eigen::Vector3d hi = lo + Eigen::Vector3d::Constant(tile_edge_);
      const auto within = [&](std::uint32_t index, double r) {
        const Eigen::Vector3d q = in.points[index].cast<double>();
        return ((lo - q).cwiseMax(0.0) + (q - hi).cwiseMax(0.0)).squaredNorm() <= r * r;
      };
      // The points read, collected at each reach; the last reach's are the tile's input.
      std::vector<std::pair<std::uint32_t, bool>> points;
      reach = std::max(2.0 * halo_, tile_edge_ / 8.0);
      for (;;) {
        reach = std::min(reach, 2.0 * tile_edge_);
        ring = reach > tile_edge_ ? 2 : 1;
        points.clear();
        for_each_around(key, ring, [&](std::uint64_t k, const auto& seg) {
          for (std::size_t m = seg.begin; m < seg.end; ++m)
            if (members[m].own && within(members[m].index, reach)) points.emplace_back(members[m].index, k == key);
        });
        count = points.size();
        if (static_cast<int>(count) >= min_points || reach >= 2.0 * tile_edge_) break;
        reach *= 2.0;
      }
      // Whatever changes in the tiles read from makes this tile stale (a conservative signature).
      sig = static_cast<std::uint64_t>(ring) * 0x51ed270b27e5bd1fULL + std::bit_cast<std::uint64_t>(reach);
      for_each_around(key, ring, [&](std::uint64_t k, const auto& seg) {
        if (seg.own > 0) sig += mix(k, seg.own_signature) + (k == key ? 1 : 0);
      });
      auto old = tiles_.find(key);
      if (old != tiles_.end() && old->second.signature == sig && old->second.count == count) {
        next.emplace(key, std::move(old->second));
        continue;
      }
      std::sort(points.begin(), points.end());
      work.push_back(Work{key, std::move(points), sig, count, sg.own});
      if (old != tiles_.end()) next.emplace(key, std::move(old->second));  // kept if interrupted
      continue;
    }
    auto old = tiles_.find(key);
    if (old != tiles_.end() && old->second.signature == sig && old->second.count == count) {
      next.emplace(key, std::move(old->second));
      continue;
    }
    Work wk{key, {}, sig, count, sg.own};
    wk.points.reserve(count);
    for (std::size_t m = sg.begin; m < sg.end; ++m) wk.points.emplace_back(members[m].index, members[m].own);
    work.push_back(std::move(wk));
    if (old != tiles_.end()) next.emplace(key, std::move(old->second));  // kept if interrupted
  }
  tiles_ = std::move(next);
  stats.tiling_ms = ms_since(t_start);

  // 3. The changed tiles, in parallel (each is an independent PostProcessor run).
  std::vector<std::optional<Tile>> done(work.size());
  std::vector<PostprocessStats> tile_stats(work.size());
  tbb::parallel_for(std::size_t{0}, work.size(), [&](std::size_t w) {
    if (interrupt && interrupt->load()) return;
    const Work& wk = work[w];
    const std::size_t m = wk.points.size();
    PointCloud sub;
    sub.points.reserve(m);
    if (normals) sub.normals.reserve(m);
    if (colors) sub.colors.reserve(m);
    for (const ScalarField* f : scalars) {
      sub.scalars.push_back({f->name, {}});
      sub.scalars.back().values.reserve(m);
    }
    std::vector<std::uint8_t> own(m, 0);
    for (std::size_t j = 0; j < m; ++j) {
      const auto [index, is_own] = wk.points[j];
      own[j] = is_own ? 1 : 0;
      sub.points.push_back(in.points[index]);
      if (normals) sub.normals.push_back(in.normals[index]);
      if (colors) sub.colors.push_back(in.colors[index]);
      for (std::size_t s = 0; s < scalars.size(); ++s) sub.scalars[s].values.push_back(scalars[s]->values[index]);
    }
    std::vector<std::uint32_t> kept;
    const PointCloud out = post_.process(sub, kept, &tile_stats[w]);
    std::vector<std::uint8_t> take(out.size(), 0);
    for (std::size_t j = 0; j < out.size(); ++j) take[j] = own[kept[j]];
    Tile t;
    t.signature = wk.signature;
    t.count = wk.count;
    t.own_points = wk.own;
    t.out = select(out, take);
    done[w] = std::move(t);
  });
  for (std::size_t w = 0; w < work.size(); ++w) {
    if (!done[w]) continue;
    tiles_[work[w].key] = std::move(*done[w]);
    const PostprocessStats& ts = tile_stats[w];
    ++stats.tiles_processed;
    stats.tile_points += ts.input_points;
    stats.graph_ms += ts.graph_ms;
    stats.outlier_ms += ts.outlier_ms;
    stats.restrict_ms += ts.restrict_ms;
    stats.denoise_ms += ts.denoise_ms;
    stats.graph_k = std::max(stats.graph_k, ts.graph_k);
  }

  // 4. The output, tile by tile in key order; an attribute is kept when every tile has it.
  const auto t_asm = std::chrono::steady_clock::now();
  PointCloud result;
  std::size_t total = 0, own_total = 0;
  bool all_normals = true, all_colors = true;
  std::vector<std::string> names;
  bool first = true;
  for (const auto& [key, t] : tiles_) {
    total += t.out.size();
    own_total += t.own_points;
    if (t.out.empty()) continue;
    all_normals = all_normals && t.out.normals.size() == t.out.size();
    all_colors = all_colors && t.out.colors.size() == t.out.size();
    std::vector<std::string> tn;
    for (const auto& f : t.out.scalars) tn.push_back(f.name);
    if (first) {
      names = tn;
      first = false;
    } else {
      std::erase_if(names, [&](const std::string& nm) { return std::find(tn.begin(), tn.end(), nm) == tn.end(); });
    }
  }
  result.points.reserve(total);
  if (all_normals) result.normals.reserve(total);
  if (all_colors) result.colors.reserve(total);
  for (const auto& nm : names) {
    result.scalars.push_back({nm, {}});
    result.scalars.back().values.reserve(total);
  }
  for (const auto& [key, t] : tiles_) {
    result.points.insert(result.points.end(), t.out.points.begin(), t.out.points.end());
    if (all_normals) result.normals.insert(result.normals.end(), t.out.normals.begin(), t.out.normals.end());
    if (all_colors) result.colors.insert(result.colors.end(), t.out.colors.begin(), t.out.colors.end());
    for (auto& f : result.scalars) {
      const ScalarField* src = t.out.scalar(f.name);
      if (src) f.values.insert(f.values.end(), src->values.begin(), src->values.end());
    }
  }
  stats.assemble_ms = ms_since(t_asm);
  stats.outliers_removed = own_total - std::min(own_total, total);
  stats.output_points = result.size();
  stats.total_ms = ms_since(t_start);
  if (stats_out) *stats_out = stats;
  return result;
}

}  // namespace qdslam
