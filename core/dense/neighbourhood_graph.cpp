// Neighbourhood graph construction (see neighbourhood_graph.hpp).
#include "core/dense/neighbourhood_graph.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>

namespace qdslam {
namespace {

bool pose_is_sane(const SE3d& T) {
  if (!T.matrix().allFinite()) return false;
  const Eigen::Matrix3d R = T.linear();
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-6 && R.determinant() > 0.0;
}

std::string fmt(double v) {
  std::ostringstream os;
  os.precision(3);
  os << v;
  return os.str();
}

}  // namespace

NeighbourhoodGraph build_neighbourhood_graph(std::span<const GraphKeyframe> keyframes, const DensifyConfig& config,
                                             const PinholeCamera& camera) {
  NeighbourhoodGraph g;
  std::vector<const GraphKeyframe*> usable;
  for (const GraphKeyframe& k : keyframes) {
    if (!pose_is_sane(k.T_w_c)) {
      g.rejected.push_back({k.id, "non-finite or non-rigid pose"});
    } else if (!(k.median_depth > 0.0) || !std::isfinite(k.median_depth)) {
      g.rejected.push_back({k.id, "no map points to estimate its median depth"});
    } else {
      usable.push_back(&k);
    }
  }
  if (config.reference_spacing > 0.0) {
    // In id order (creation order): adding keyframes to a map leaves earlier choices as they were.
    std::sort(usable.begin(), usable.end(),
              [](const GraphKeyframe* a, const GraphKeyframe* b) { return a->id < b->id; });
    const double spacing_cos = std::cos(kSpacingAxisDeg * M_PI / 180.0);
    std::vector<const GraphKeyframe*> members;
    for (const GraphKeyframe* k : usable) {
      const GraphKeyframe* near = nullptr;
      for (const GraphKeyframe* m : members)
        if ((m->T_w_c.translation() - k->T_w_c.translation()).norm() < config.reference_spacing * k->median_depth &&
            m->T_w_c.linear().col(2).dot(k->T_w_c.linear().col(2)) >= spacing_cos) {
          near = m;
          break;
        }
      if (near) {
        g.rejected.push_back({k->id, "within reference_spacing " + fmt(config.reference_spacing) +
                                         " of the depth of keyframe " + std::to_string(near->id)});
      } else {
        members.push_back(k);
      }
    }
    usable = std::move(members);
  }
  const double mid = 0.5 * (config.alpha_min + config.alpha_max);
  const double half = std::max(0.5 * (config.alpha_max - config.alpha_min), 1e-12);
  const double min_cos = std::cos(kMaxAxisAngleDeg * M_PI / 180.0);
  std::map<std::pair<KeyframeId, KeyframeId>, GraphEdge> chosen;
  std::map<KeyframeId, double> nearest_alpha;  // for the rejection message
  for (const GraphKeyframe* ki : usable) {
    const Eigen::Vector3d ci = ki->T_w_c.translation();
    const Eigen::Vector3d zi = ki->T_w_c.linear().col(2);
    const Eigen::Vector3d look_w = ki->T_w_c * Eigen::Vector3d(0.0, 0.0, ki->median_depth);
    std::vector<GraphEdge> cands;
    double closest = std::numeric_limits<double>::infinity();
    for (const GraphKeyframe* kj : usable) {
      if (kj->id == ki->id) continue;
      const double alpha = (kj->T_w_c.translation() - ci).norm() / ki->median_depth;
      if (std::abs(alpha - mid) < std::abs(closest - mid)) closest = alpha;
      if (!(alpha >= config.alpha_min && alpha <= config.alpha_max) || alpha <= 0.0) continue;
      const double cosang = zi.dot(kj->T_w_c.linear().col(2));
      if (cosang < min_cos) continue;
      // The centre of i's view at its median depth must be in j's image, or the pair sees
      // different parts of the scene.
      const auto px = camera.project(kj->T_w_c.inverse() * look_w);
      if (!px || !camera.in_image(*px)) continue;
      GraphEdge e;
      e.first = std::min(ki->id, kj->id);
      e.second = std::max(ki->id, kj->id);
      const GraphKeyframe* f = e.first == ki->id ? ki : kj;
      e.alpha = (kj->T_w_c.translation() - ci).norm() / f->median_depth;
      e.cost = std::abs(alpha - mid) / half + kAxisWeight * (1.0 - cosang);
      cands.push_back(e);
    }
    nearest_alpha[ki->id] = closest;
    std::sort(cands.begin(), cands.end(), [](const GraphEdge& a, const GraphEdge& b) {
      return a.cost < b.cost || (a.cost == b.cost && std::tie(a.first, a.second) < std::tie(b.first, b.second));
    });
    const std::size_t keep = std::min(cands.size(), static_cast<std::size_t>(std::max(1, config.max_neighbours)));
    for (std::size_t c = 0; c < keep; ++c) {
      const auto key = std::make_pair(cands[c].first, cands[c].second);
      auto it = chosen.find(key);
      if (it == chosen.end() || cands[c].cost < it->second.cost) chosen[key] = cands[c];
    }
  }
  std::map<KeyframeId, bool> has_edge;
  for (const auto& [key, e] : chosen) {
    g.edges.push_back(e);
    has_edge[e.first] = has_edge[e.second] = true;
  }
  for (const GraphKeyframe* k : usable) {
    if (has_edge.count(k->id)) continue;
    const double a = nearest_alpha[k->id];
    g.rejected.push_back({k->id, "no keyframe with baseline / depth in [" + fmt(config.alpha_min) + ", " +
                                     fmt(config.alpha_max) + "] and an overlapping view" +
                                     (std::isfinite(a) ? " (nearest alpha " + fmt(a) + ")" : "")});
  }
  return g;
}

NeighbourhoodGraph build_neighbourhood_graph(const MapSnapshot& snapshot, const DensifyConfig& config,
                                             const PinholeCamera& camera) {
  std::vector<GraphKeyframe> kfs;
  for (KeyframeId id : snapshot.keyframe_order) {
    const auto* kf = snapshot.keyframe(id);
    if (!kf) continue;
    kfs.push_back({id, kf->T_w_c, keyframe_median_depth(snapshot, *kf).value_or(0.0)});
  }
  return build_neighbourhood_graph(kfs, config, camera);
}

}  // namespace qdslam
