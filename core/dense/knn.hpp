// Exact k-nearest-neighbour graphs of point clouds, computed once and shared by the outlier
// filter and the denoiser (plugin_api.hpp, NeighbourGraph). A uniform voxel hash sized from the
// cloud's own neighbour distances plus TBB-parallel queries per cell: the points of a cell search
// the 27 surrounding cells, and a point whose k-th neighbour may lie further out falls back to an
// exact search over growing shells of cells. No k-d tree: core depends on OpenCV, Eigen and TBB only.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "core/dense/plugin_api.hpp"
#include "core/geometry/point_cloud.hpp"

namespace qdslam {

// k nearest neighbours of every point (the point itself excluded, duplicates included), ascending
// distance, ties broken by the lower index. k is clamped to size() - 1; a cloud of fewer than two
// points gives an empty graph (k = 0). Throws InputError for a non-finite point or k < 1.
NeighbourGraph compute_knn_graph(std::span<const Eigen::Vector3f> points, int k);
inline NeighbourGraph compute_knn_graph(const PointCloud& cloud, int k) { return compute_knn_graph(cloud.points, k); }

// The graph of the points with keep[i] != 0, re-indexed in their order (`kept_points` are those
// points), each row its `k` nearest kept neighbours (k clamped to kept - 1). Rows come from `graph`
// wherever it still holds k kept neighbours (then they are exactly the nearest kept ones); the few
// other rows are searched again among `kept_points`. Move the graph in: its arrays are reused.
NeighbourGraph restrict_graph(NeighbourGraph graph, std::span<const std::uint8_t> keep,
                              std::span<const Eigen::Vector3f> kept_points, int k);

}  // namespace qdslam
