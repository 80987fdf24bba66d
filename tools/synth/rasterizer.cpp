// Block-culled, band-parallel fixed-point rasterisation of the scene mesh.
#include "tools/synth/rasterizer.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace qdslam::synth {
namespace {

constexpr int kSubBits = 8;  // sub-pixel precision of the fixed-point vertex positions
constexpr std::int64_t kOne = std::int64_t{1} << kSubBits;
constexpr int kBandRows = 32;
constexpr float kMaxCoord = 1.0e6f;  // raster coordinates beyond this are off-screen garbage

// Tie rule for pixels exactly on an edge: of the two directions an edge can be walked in,
// exactly one claims them, so the two triangles sharing it never both (or neither) cover it.
bool owns_ties(std::int64_t dx, std::int64_t dy) { return dy > 0 || (dy == 0 && dx < 0); }

// Raster coordinate -> fixed point, rounding half away from zero (std::llround is a library call).
std::int64_t to_fixed(float v) {
  const float f = v * static_cast<float>(kOne);
  return static_cast<std::int64_t>(f >= 0.0f ? f + 0.5f : f - 0.5f);
}

}  // namespace

Rasterizer::Rasterizer(const Scene& scene) : scene_(&scene) {
  const auto& V = scene.mesh().vertices;
  vertices_.resize(V.size());
  for (std::size_t i = 0; i < V.size(); ++i) vertices_[i] = V[i].cast<float>();
  cv_.resize(V.size());
}

void Rasterizer::set_deformation(std::vector<Eigen::Vector3f> direction) {
  deformation_ = std::move(direction);
  deformation_max_ = 0.0f;
  for (const auto& d : deformation_) deformation_max_ = std::max(deformation_max_, d.norm());
}

void Rasterizer::render(const SE3d& T_w_c, const RasterCamera& cam, VisibilityBuffer& out, float amount) {
  const bool deformed = amount != 0.0f && !deformation_.empty();
  const SE3d T_c_w = T_w_c.inverse();
  const Eigen::Matrix3d R = T_c_w.linear();
  const Eigen::Vector3d t = T_c_w.translation();
  const auto& blocks = scene_->blocks();

  // Frustum planes through the camera centre (inward normals), in camera coordinates.
  const double fx = cam.fx, fy = cam.fy, cx = cam.cx, cy = cam.cy;
  const double W = cam.width, H = cam.height;
  const Eigen::Vector3d planes[4] = {{fx, 0.0, cx + 0.5}, {-fx, 0.0, W - 0.5 - cx}, {0.0, fy, cy + 0.5},
                                     {0.0, -fy, H - 0.5 - cy}};
  visible_.clear();
  block_ymin_.assign(blocks.size(), 0.0f);
  block_ymax_.assign(blocks.size(), 0.0f);
  for (std::size_t b = 0; b < blocks.size(); ++b) {
    Eigen::AlignedBox3d box = blocks[b].box;
    if (deformed) {
      const double margin = std::abs(amount) * deformation_max_;
      box.min().array() -= margin;
      box.max().array() += margin;
    }
    Eigen::Vector3d corners[8];
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d p = box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(k));
      corners[k] = R * p + t;
    }
    bool culled = true;
    for (const auto& c : corners) culled = culled && c.z() < kNear;
    for (int pl = 0; pl < 4 && !culled; ++pl) {
      bool all_out = true;
      for (const auto& c : corners) all_out = all_out && planes[pl].dot(c) < 0.0;
      culled = all_out;
    }
    if (culled) continue;
    double ymin = std::numeric_limits<double>::infinity(), ymax = -ymin;
    bool behind = false;
    for (const auto& c : corners) {
      if (c.z() < kNear) {
        behind = true;
        break;
      }
      const double sy = fy * c.y() / c.z() + cy;
      ymin = std::min(ymin, sy);
      ymax = std::max(ymax, sy);
    }
    if (behind) {
      ymin = -1.0;
      ymax = H;
    }
    block_ymin_[b] = static_cast<float>(ymin);
    block_ymax_[b] = static_cast<float>(ymax);
    visible_.push_back(static_cast<int>(b));
  }

  // Camera-frame vertices of the visible blocks. Neighbouring blocks share their border vertices:
  // the parallel pass writes each block's vertices but its last row and column (no two tasks write
  // one vertex: that was a data race, if a harmless-looking one), a serial pass then those borders.
  const Eigen::Matrix3f Rf = R.cast<float>();
  const Eigen::Vector3f tf = t.cast<float>();
  const float ffx = static_cast<float>(fx), ffy = static_cast<float>(fy);
  const float fcx = static_cast<float>(cx), fcy = static_cast<float>(cy);
  const int nx = scene_->grid_nx();
  const auto transform = [&](int i, int j) {
    const auto v = static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i);
    const Eigen::Vector3f p = deformed ? Eigen::Vector3f(Rf * (vertices_[v] + amount * deformation_[v]) + tf)
                                       : Eigen::Vector3f(Rf * vertices_[v] + tf);
    CameraVertex& c = cv_[v];
    c.x = p.x();
    c.y = p.y();
    c.z = p.z();
    if (p.z() >= kNear) {
      c.sx = ffx * p.x() / p.z() + fcx;
      c.sy = ffy * p.y() / p.z() + fcy;
    } else {
      c.sx = c.sy = std::numeric_limits<float>::quiet_NaN();
    }
  };
  tbb::parallel_for(std::size_t{0}, visible_.size(), [&](std::size_t k) {
    const auto& blk = blocks[static_cast<std::size_t>(visible_[k])];
    for (int j = blk.cell_j0; j < blk.cell_j1; ++j)
      for (int i = blk.cell_i0; i < blk.cell_i1; ++i) transform(i, j);
  });
  for (int b : visible_) {
    const auto& blk = blocks[static_cast<std::size_t>(b)];
    for (int i = blk.cell_i0; i <= blk.cell_i1; ++i) transform(i, blk.cell_j1);
    for (int j = blk.cell_j0; j < blk.cell_j1; ++j) transform(blk.cell_i1, j);
  }

  out.width = cam.width;
  out.height = cam.height;
  const std::size_t n = static_cast<std::size_t>(cam.width) * static_cast<std::size_t>(cam.height);
  out.inv_z.assign(n, 0.0f);
  out.face.assign(n, -1);
  const int bands = (cam.height + kBandRows - 1) / kBandRows;
  tbb::parallel_for(0, bands, [&](int band) {
    rasterize_band(band * kBandRows, std::min((band + 1) * kBandRows, cam.height), cam, out);
  });
}

void Rasterizer::rasterize_band(int y0, int y1, const RasterCamera& cam, VisibilityBuffer& out) const {
  const auto& blocks = scene_->blocks();
  const auto& faces = scene_->mesh().faces;
  const int W = cam.width;
  for (int b : visible_) {
    const auto bi = static_cast<std::size_t>(b);
    if (block_ymax_[bi] < static_cast<float>(y0) - 1.0f || block_ymin_[bi] > static_cast<float>(y1) + 1.0f) continue;
    const MeshBlock& blk = blocks[bi];
    for (int f = blk.face_begin; f < blk.face_end; ++f) {
      const Eigen::Vector3i& tri = faces[static_cast<std::size_t>(f)];
      const CameraVertex* A = &cv_[static_cast<std::size_t>(tri[0])];
      const CameraVertex* B = &cv_[static_cast<std::size_t>(tri[1])];
      const CameraVertex* C = &cv_[static_cast<std::size_t>(tri[2])];
      if (!(A->z >= kNear && B->z >= kNear && C->z >= kNear)) continue;
      const float fminy = std::min({A->sy, B->sy, C->sy}), fmaxy = std::max({A->sy, B->sy, C->sy});
      if (fmaxy < static_cast<float>(y0) - 0.5f || fminy > static_cast<float>(y1) - 0.5f) continue;
      const float fminx = std::min({A->sx, B->sx, C->sx}), fmaxx = std::max({A->sx, B->sx, C->sx});
      if (fmaxx < -0.5f || fminx > static_cast<float>(W) - 0.5f) continue;
      if (fminx < -kMaxCoord || fmaxx > kMaxCoord || fminy < -kMaxCoord || fmaxy > kMaxCoord) continue;

      std::int64_t ax = to_fixed(A->sx), ay = to_fixed(A->sy);
      std::int64_t bx = to_fixed(B->sx), by = to_fixed(B->sy);
      std::int64_t cx = to_fixed(C->sx), cy = to_fixed(C->sy);
      std::int64_t area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
      // Front faces (counter-clockwise seen from outside the tissue) have negative area in
      // y-down raster coordinates; flip them to positive and drop the back faces.
      if (area >= 0) continue;
      std::swap(bx, cx);
      std::swap(by, cy);
      std::swap(B, C);
      area = -area;

      // Bounding box from the fixed-point coordinates the coverage test uses (C++20 >> floors).
      const auto fl = [](std::int64_t v) { return static_cast<int>(v >> kSubBits); };
      const auto ce = [](std::int64_t v) { return static_cast<int>(-((-v) >> kSubBits)); };
      const int px0 = std::max(0, ce(std::min({ax, bx, cx})));
      const int px1 = std::min(W - 1, fl(std::max({ax, bx, cx})));
      const int py0 = std::max(y0, ce(std::min({ay, by, cy})));
      const int py1 = std::min(y1 - 1, fl(std::max({ay, by, cy})));
      if (px0 > px1 || py0 > py1) continue;

      // Edge functions E_ab, E_bc, E_ca: all >= 0 inside; bias 1 unit off ties not owned.
      const std::int64_t bias_ab = owns_ties(bx - ax, by - ay) ? 0 : -1;
      const std::int64_t bias_bc = owns_ties(cx - bx, cy - by) ? 0 : -1;
      const std::int64_t bias_ca = owns_ties(ax - cx, ay - cy) ? 0 : -1;
      const std::int64_t sx0 = px0 * kOne, sy0 = py0 * kOne;
      auto edge = [](std::int64_t x0, std::int64_t yy0, std::int64_t x1, std::int64_t yy1, std::int64_t px, std::int64_t py) {
        return (x1 - x0) * (py - yy0) - (yy1 - yy0) * (px - x0);
      };
      std::int64_t row_ab = edge(ax, ay, bx, by, sx0, sy0);
      std::int64_t row_bc = edge(bx, by, cx, cy, sx0, sy0);
      std::int64_t row_ca = edge(cx, cy, ax, ay, sx0, sy0);
      const std::int64_t dx_ab = -(by - ay) * kOne, dy_ab = (bx - ax) * kOne;
      const std::int64_t dx_bc = -(cy - by) * kOne, dy_bc = (cx - bx) * kOne;
      const std::int64_t dx_ca = -(ay - cy) * kOne, dy_ca = (ax - cx) * kOne;
      const float inv_area = 1.0f / static_cast<float>(area);
      const float iza = 1.0f / A->z, izb = 1.0f / B->z, izc = 1.0f / C->z;

      for (int py = py0; py <= py1; ++py) {
        std::int64_t e_ab = row_ab, e_bc = row_bc, e_ca = row_ca;
        const std::size_t row = static_cast<std::size_t>(py) * static_cast<std::size_t>(W);
        for (int px = px0; px <= px1; ++px) {
          if (e_ab + bias_ab >= 0 && e_bc + bias_bc >= 0 && e_ca + bias_ca >= 0) {
            // Barycentric weight of a is E_bc / area, of b is E_ca / area, of c is E_ab / area.
            const float iz = (static_cast<float>(e_bc) * iza + static_cast<float>(e_ca) * izb +
                              static_cast<float>(e_ab) * izc) * inv_area;
            const std::size_t p = row + static_cast<std::size_t>(px);
            if (iz > out.inv_z[p]) {
              out.inv_z[p] = iz;
              out.face[p] = f;
            }
          }
          e_ab += dx_ab;
          e_bc += dx_bc;
          e_ca += dx_ca;
        }
        row_ab += dy_ab;
        row_bc += dy_bc;
        row_ca += dy_ca;
      }
    }
  }
}

}  // namespace qdslam::synth
