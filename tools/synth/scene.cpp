// Heightfield of the synthetic abdominal cavity, its ground-truth mesh and exact ray casting.
#include "tools/synth/scene.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/base/error.hpp"
#include "tools/synth/noise.hpp"

namespace qdslam::synth {
namespace {

constexpr double kSoftness = 2.5;     // mm, smooth-max softness: creases between organs
constexpr double kWallStart = 0.70;   // superellipse radius where the walls begin to rise
constexpr double kWallHeight = 55.0;  // mm at the edge of the floor
constexpr int kBlockCells = 32;

double deg(double d) { return d * std::numbers::pi / 180.0; }

}  // namespace

std::optional<double> intersect_triangle(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                         const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                         const Eigen::Vector3d& c) {
  const Eigen::Vector3d e1 = b - a, e2 = c - a;
  const Eigen::Vector3d p = d.cross(e2);
  const double det = e1.dot(p);
  if (std::abs(det) < 1e-18) return std::nullopt;
  const double inv = 1.0 / det;
  const Eigen::Vector3d s = o - a;
  const double u = s.dot(p) * inv;
  constexpr double kEps = 1e-9;
  if (u < -kEps || u > 1.0 + kEps) return std::nullopt;
  const Eigen::Vector3d q = s.cross(e1);
  const double v = d.dot(q) * inv;
  if (v < -kEps || u + v > 1.0 + kEps) return std::nullopt;
  const double t = e2.dot(q) * inv;
  if (t <= 1e-9) return std::nullopt;
  return t;
}

Scene::Scene(const SceneOptions& options) : options_(options) {
  if (!(options.spacing_mm >= 0.1 && options.spacing_mm <= 5.0)) {
    throw ConfigError("scene mesh spacing " + std::to_string(options.spacing_mm) +
                      " mm is out of the allowed range [0.1, 5]");
  }
  make_lobes();
  build_mesh();
}

void Scene::make_lobes() {
  SplitMix rng(hash_combine(options_.seed, 0x5ce4e));
  auto jitter = [&](double v, double rel) { return v * (1.0 + rng.uniform(-rel, rel)); };
  auto add = [&](Tissue t, double cx, double cy, double rx, double ry, double angle_deg, double h, double p) {
    Lobe l;
    l.tissue = t;
    l.centre = {cx + rng.uniform(-8.0, 8.0), cy + rng.uniform(-6.0, 6.0)};
    l.radius_x = jitter(rx, 0.15);
    l.radius_y = jitter(ry, 0.15);
    l.angle = deg(angle_deg + rng.uniform(-20.0, 20.0));
    l.height = jitter(h, 0.15);
    l.power = p;
    l.cos_angle = std::cos(l.angle);
    l.sin_angle = std::sin(l.angle);
    lobes_.push_back(l);
  };
  // Large, low-curvature liver lobes, a small tight gallbladder, a medium stomach and a
  // cluster of elongated bowel loops: a spread of curvatures for the densifier to face.
  add(Tissue::kLiver, -48, 38, 62, 40, 15, 32, 3.0);
  add(Tissue::kLiver, -2, 58, 38, 24, -10, 26, 2.6);
  add(Tissue::kGallbladder, -18, 10, 10, 21, -35, 22, 2.0);
  add(Tissue::kStomach, 56, 32, 40, 31, -20, 25, 2.4);
  const int loops = 7;
  for (int k = 0; k < loops; ++k) {
    const double cx = -62.0 + 128.0 * (k + 0.5) / loops;
    const double cy = -38.0 + 16.0 * std::sin(1.7 * k);
    add(Tissue::kBowel, cx, cy, 9.0, 26.0, 25.0 * std::sin(2.3 * k + 0.4), 15.0, 2.0);
  }
  add(Tissue::kBowel, -30, -72, 8.0, 30.0, 80, 12.0, 2.0);
  add(Tissue::kBowel, 35, -72, 8.0, 28.0, 100, 12.0, 2.0);
}

double Scene::smooth_max_terms(double x, double y, double* weights, Eigen::Vector2d* grad) const {
  // Floor: a gentle undulation of the peritoneum. Term 0 of the smooth maximum.
  const double fa = x / 37.0 + 0.7, fb = y / 29.0 - 0.3;
  const double floor_h = 3.0 * std::sin(fa) * std::cos(fb);
  const Eigen::Vector2d floor_g(3.0 / 37.0 * std::cos(fa) * std::cos(fb), -3.0 / 29.0 * std::sin(fa) * std::sin(fb));

  const std::size_t n = lobes_.size();
  double hk[32];
  Eigen::Vector2d gk[32];
  double hmax = floor_h;
  for (std::size_t k = 0; k < n; ++k) {
    const Lobe& l = lobes_[k];
    const double c = l.cos_angle, s = l.sin_angle;
    const double dx = x - l.centre.x(), dy = y - l.centre.y();
    const double a = c * dx + s * dy, b = -s * dx + c * dy;
    const double q2 = (a * a) / (l.radius_x * l.radius_x) + (b * b) / (l.radius_y * l.radius_y);
    const double half_p = 0.5 * l.power;
    const double qp = half_p == 1.0 ? q2 : std::pow(q2, half_p);
    const double h = l.height * std::exp(-0.5 * qp);
    // dh/dq2 = -0.5 * half_p * q2^(half_p - 1) * h
    const double dq = half_p == 1.0 ? -0.5 * h : (q2 > 0 ? -0.5 * half_p * qp / q2 * h : 0.0);
    const double da = dq * 2.0 * a / (l.radius_x * l.radius_x);
    const double db = dq * 2.0 * b / (l.radius_y * l.radius_y);
    hk[k] = h;
    gk[k] = {da * c - db * s, da * s + db * c};
    hmax = std::max(hmax, h);
  }
  // Log-sum-exp, shifted by the maximum for stability.
  double sum = std::exp((floor_h - hmax) / kSoftness);
  double w[33];
  w[0] = sum;
  for (std::size_t k = 0; k < n; ++k) {
    w[k + 1] = std::exp((hk[k] - hmax) / kSoftness);
    sum += w[k + 1];
  }
  const double hs = hmax + kSoftness * std::log(sum);
  if (weights) {
    for (std::size_t k = 0; k <= n; ++k) weights[k] = w[k] / sum;
  }
  if (grad) {
    Eigen::Vector2d g = floor_g * (w[0] / sum);
    for (std::size_t k = 0; k < n; ++k) g += gk[k] * (w[k + 1] / sum);
    *grad = g;
  }
  return hs;
}

double Scene::wall_weight(double x, double y) const {
  const double ax = 0.5 * options_.size_x_mm, ay = 0.5 * options_.size_y_mm;
  const double ux = x / ax, uy = y / ay;
  const double r = std::sqrt(std::sqrt(ux * ux * ux * ux + uy * uy * uy * uy));
  return std::clamp((r - kWallStart) / (1.0 - kWallStart) * 1.6, 0.0, 1.0);
}

double Scene::height_and_gradient(double x, double y, Eigen::Vector2d* grad) const {
  double h = smooth_max_terms(x, y, nullptr, grad);
  const double ax = 0.5 * options_.size_x_mm, ay = 0.5 * options_.size_y_mm;
  const double ux = x / ax, uy = y / ay;
  const double r4 = ux * ux * ux * ux + uy * uy * uy * uy;
  const double r = std::sqrt(std::sqrt(r4));
  const double u = (r - kWallStart) / (1.0 - kWallStart);
  if (u > 0.0) {
    h += kWallHeight * u * u;
    if (grad) {
      const double dwdr = 2.0 * kWallHeight * u / (1.0 - kWallStart);
      const double r3 = r * r * r;
      grad->x() += dwdr * ux * ux * ux / (ax * r3);
      grad->y() += dwdr * uy * uy * uy / (ay * r3);
    }
  }
  return h;
}

double Scene::height(double x, double y) const { return height_and_gradient(x, y, nullptr); }

Eigen::Vector2d Scene::gradient(double x, double y) const {
  Eigen::Vector2d g;
  height_and_gradient(x, y, &g);
  return g;
}

Eigen::Vector3d Scene::normal(double x, double y) const {
  const Eigen::Vector2d g = gradient(x, y);
  return Eigen::Vector3d(-g.x(), -g.y(), 1.0).normalized();
}

std::array<float, kTissueCount> Scene::tissue_weights(double x, double y) const {
  double w[33];
  smooth_max_terms(x, y, w, nullptr);
  std::array<float, kTissueCount> out{};
  out[0] = static_cast<float>(w[0]);
  for (std::size_t k = 0; k < lobes_.size(); ++k)
    out[static_cast<std::size_t>(lobes_[k].tissue)] += static_cast<float>(w[k + 1]);
  // The walls are parietal peritoneum whatever lobe they rise under.
  const float ww = static_cast<float>(wall_weight(x, y));
  for (auto& v : out) v *= (1.0f - ww);
  out[0] += ww;
  return out;
}

void Scene::build_mesh() {
  spacing_ = options_.spacing_mm;
  nx_ = static_cast<int>(std::lround(options_.size_x_mm / spacing_)) + 1;
  ny_ = static_cast<int>(std::lround(options_.size_y_mm / spacing_)) + 1;
  x0_ = -0.5 * (nx_ - 1) * spacing_;
  y0_ = -0.5 * (ny_ - 1) * spacing_;
  const auto nv = static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_);
  mesh_.vertices.resize(nv);
  mesh_.normals.resize(nv);
  tbb::parallel_for(0, ny_, [&](int j) {
    for (int i = 0; i < nx_; ++i) {
      const double x = x0_ + i * spacing_, y = y0_ + j * spacing_;
      const auto v = static_cast<std::size_t>(j) * static_cast<std::size_t>(nx_) + static_cast<std::size_t>(i);
      Eigen::Vector2d g;
      mesh_.vertices[v] = {x, y, height_and_gradient(x, y, &g)};
      mesh_.normals[v] = Eigen::Vector3d(-g.x(), -g.y(), 1.0).normalized().cast<float>();
    }
  });
  z_max_ = -std::numeric_limits<double>::infinity();
  for (const auto& v : mesh_.vertices) z_max_ = std::max(z_max_, v.z());

  // Faces block by block so a culled block skips a contiguous face range.
  const int cells_x = nx_ - 1, cells_y = ny_ - 1;
  mesh_.faces.reserve(static_cast<std::size_t>(cells_x) * static_cast<std::size_t>(cells_y) * 2);
  for (int bj = 0; bj < cells_y; bj += kBlockCells) {
    for (int bi = 0; bi < cells_x; bi += kBlockCells) {
      MeshBlock block;
      block.face_begin = static_cast<int>(mesh_.faces.size());
      block.cell_i0 = bi;
      block.cell_j0 = bj;
      block.cell_i1 = std::min(bi + kBlockCells, cells_x);
      block.cell_j1 = std::min(bj + kBlockCells, cells_y);
      for (int j = bj; j < std::min(bj + kBlockCells, cells_y); ++j) {
        for (int i = bi; i < std::min(bi + kBlockCells, cells_x); ++i) {
          const int v00 = j * nx_ + i, v10 = v00 + 1, v01 = v00 + nx_, v11 = v01 + 1;
          // Counter-clockwise seen from above: the front faces the cavity.
          mesh_.faces.emplace_back(v00, v10, v11);
          mesh_.faces.emplace_back(v00, v11, v01);
          for (int v : {v00, v10, v01, v11}) block.box.extend(mesh_.vertices[static_cast<std::size_t>(v)]);
        }
      }
      block.face_end = static_cast<int>(mesh_.faces.size());
      blocks_.push_back(block);
    }
  }
}

bool Scene::hit_cell(int i, int j, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double& t) const {
  const auto& V = mesh_.vertices;
  const auto idx = [&](int ii, int jj) { return static_cast<std::size_t>(jj) * static_cast<std::size_t>(nx_) + static_cast<std::size_t>(ii); };
  const Eigen::Vector3d& v00 = V[idx(i, j)];
  const Eigen::Vector3d& v10 = V[idx(i + 1, j)];
  const Eigen::Vector3d& v01 = V[idx(i, j + 1)];
  const Eigen::Vector3d& v11 = V[idx(i + 1, j + 1)];
  bool hit = false;
  t = std::numeric_limits<double>::infinity();
  if (auto h = intersect_triangle(o, d, v00, v10, v11)) {
    t = *h;
    hit = true;
  }
  if (auto h = intersect_triangle(o, d, v00, v11, v01); h && *h < t) {
    t = *h;
    hit = true;
  }
  return hit;
}

std::optional<double> Scene::raycast(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  double t0 = 0.0, t1 = kInf;
  const double lo[2] = {x0_, y0_};
  const double hi[2] = {x_max(), y_max()};
  for (int a = 0; a < 2; ++a) {
    if (std::abs(d[a]) < 1e-300) {
      if (o[a] < lo[a] || o[a] > hi[a]) return std::nullopt;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  // Nothing to hit above the highest vertex.
  if (d.z() < 0.0 && o.z() > z_max_) t0 = std::max(t0, (z_max_ - o.z()) / d.z());
  if (d.z() >= 0.0 && o.z() > z_max_) return std::nullopt;
  if (t0 > t1) return std::nullopt;

  const Eigen::Vector3d p = o + t0 * d;
  int i = std::clamp(static_cast<int>(std::floor((p.x() - x0_) / spacing_)), 0, nx_ - 2);
  int j = std::clamp(static_cast<int>(std::floor((p.y() - y0_) / spacing_)), 0, ny_ - 2);
  const int step_i = d.x() > 0 ? 1 : -1, step_j = d.y() > 0 ? 1 : -1;
  const double dx = std::abs(d.x()) > 1e-300 ? spacing_ / std::abs(d.x()) : kInf;
  const double dy = std::abs(d.y()) > 1e-300 ? spacing_ / std::abs(d.y()) : kInf;
  const double next_x = x0_ + (i + (step_i > 0 ? 1 : 0)) * spacing_;
  const double next_y = y0_ + (j + (step_j > 0 ? 1 : 0)) * spacing_;
  double tx = std::abs(d.x()) > 1e-300 ? (next_x - o.x()) / d.x() : kInf;
  double ty = std::abs(d.y()) > 1e-300 ? (next_y - o.y()) / d.y() : kInf;
  for (;;) {
    double t;
    if (hit_cell(i, j, o, d, t)) return t;
    if (tx < ty) {
      if (tx > t1) break;
      i += step_i;
      tx += dx;
    } else {
      if (ty > t1) break;
      j += step_j;
      ty += dy;
    }
    if (i < 0 || j < 0 || i > nx_ - 2 || j > ny_ - 2) break;
  }
  return std::nullopt;
}

}  // namespace qdslam::synth
