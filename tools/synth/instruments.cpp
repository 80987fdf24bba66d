// Grasper geometry, exact ray/capsule casting and metallic shading of the instruments.
#include "tools/synth/instruments.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>

namespace qdslam::synth {
namespace {

constexpr float kShaftRadius = 2.6f;  // a 5 mm instrument
constexpr float kJawRadius = 0.9f;
constexpr float kJawLength = 10.0f;
constexpr float kClipZ = 2.0f;  // mm: parts closer to the camera plane are not boxed exactly

// Inigo Quilez's ray/capsule intersection; rd unit length, origin at the camera centre.
// Returns the distance along rd and the outward normal.
std::optional<float> intersect_capsule(const Capsule& c, const Eigen::Vector3f& rd, Eigen::Vector3f& normal) {
  const Eigen::Vector3f ba = c.b - c.a, oa = -c.a;
  const float baba = ba.dot(ba), bard = ba.dot(rd), baoa = ba.dot(oa), rdoa = rd.dot(oa), oaoa = oa.dot(oa);
  const float r2 = c.radius * c.radius;
  const float qa = baba - bard * bard, qb = baba * rdoa - baoa * bard, qc = baba * oaoa - baoa * baoa - r2 * baba;
  const float h = qb * qb - qa * qc;
  if (h < 0.0f || qa <= 0.0f) {
    // Ray parallel to the axis or missing the infinite cylinder: only the end spheres remain.
    if (qa > 0.0f) return std::nullopt;
  } else {
    const float t = (-qb - std::sqrt(h)) / qa;
    const float y = baoa + t * bard;
    if (y > 0.0f && y < baba) {
      if (t <= 0.0f) return std::nullopt;
      normal = (oa + t * rd - ba * (y / baba)) / c.radius;
      return t;
    }
    const Eigen::Vector3f centre = y <= 0.0f ? c.a : c.b;
    const Eigen::Vector3f oc = -centre;
    const float b = rd.dot(oc), cc = oc.dot(oc) - r2, hh = b * b - cc;
    if (hh <= 0.0f) return std::nullopt;
    const float ts = -b - std::sqrt(hh);
    if (ts <= 0.0f) return std::nullopt;
    normal = (ts * rd - centre) / c.radius;
    return ts;
  }
  // Degenerate (parallel) case: test both end spheres.
  std::optional<float> best;
  for (const Eigen::Vector3f& centre : {c.a, c.b}) {
    const float b = -rd.dot(centre), cc = centre.dot(centre) - r2, hh = b * b - cc;
    if (hh <= 0.0f) continue;
    const float ts = -b - std::sqrt(hh);
    if (ts > 0.0f && (!best || ts < *best)) {
      best = ts;
      normal = (ts * rd - centre) / c.radius;
    }
  }
  return best;
}

}  // namespace

Instrument make_grasper(const Eigen::Vector3d& port, const Eigen::Vector3d& tip, double opening, double roll) {
  Instrument ins;
  const Eigen::Vector3d axis = (tip - port).normalized();
  // A jaw hinge axis perpendicular to the shaft, rolled about it.
  Eigen::Vector3d side = axis.cross(Eigen::Vector3d::UnitZ());
  if (side.norm() < 1e-6) side = axis.cross(Eigen::Vector3d::UnitX());
  side.normalize();
  side = Eigen::AngleAxisd(roll, axis) * side;
  const Eigen::Vector3d up = axis.cross(side);
  Capsule shaft;
  shaft.a = port.cast<float>();
  shaft.b = tip.cast<float>();
  shaft.radius = kShaftRadius;
  shaft.albedo = 0.06f;
  shaft.specular = 1.0f;
  ins.parts.push_back(shaft);
  // The clevis: a short, slightly thinner collar the jaws hinge in.
  Capsule clevis = shaft;
  clevis.a = (tip - 4.0 * axis).cast<float>();
  clevis.b = (tip + 2.0 * axis).cast<float>();
  clevis.radius = 2.0f;
  clevis.albedo = 0.10f;
  clevis.specular = 1.3f;
  ins.parts.push_back(clevis);
  for (double s : {-1.0, 1.0}) {
    const Eigen::Vector3d dir = std::cos(0.5 * opening) * axis + s * std::sin(0.5 * opening) * up;
    Capsule jaw;
    jaw.a = (tip + 1.5 * axis).cast<float>();
    jaw.b = (tip + 1.5 * axis + kJawLength * dir).cast<float>();
    jaw.radius = kJawRadius;
    jaw.albedo = 0.11f;
    jaw.specular = 1.4f;
    ins.parts.push_back(jaw);
  }
  return ins;
}

InstrumentCaster::InstrumentCaster(std::vector<Capsule> parts_c, double fx, double fy, double cx, double cy,
                                   double margin_px)
    : parts_(std::move(parts_c)) {
  double bx0 = std::numeric_limits<double>::infinity(), bx1 = -bx0, by0 = bx0, by1 = -bx0;
  std::vector<Capsule> kept;
  for (const Capsule& c : parts_) {
    Eigen::Vector3f a = c.a, b = c.b;
    // Clip the axis to the half space in front of the camera (less a radius: the skin of a
    // capsule whose axis is just behind can still be in front).
    const float zc = kClipZ - c.radius;
    if (a.z() < zc && b.z() < zc) continue;
    if (a.z() < zc) a = a + (b - a) * ((zc - a.z()) / (b.z() - a.z()));
    if (b.z() < zc) b = b + (a - b) * ((zc - b.z()) / (a.z() - b.z()));
    kept.push_back(c);
    const double zmin = std::max<double>(std::min(a.z(), b.z()) - c.radius, 0.5);
    // Off-axis spheres project to ellipses up to about twice their on-axis radius here.
    const double rad = 2.0 * c.radius * std::max(fx, fy) / zmin + margin_px;
    for (const Eigen::Vector3f& p : {a, b}) {
      const double z = std::max<double>(p.z(), 0.5);
      const double u = fx * p.x() / z + cx, v = fy * p.y() / z + cy;
      bx0 = std::min(bx0, u - rad);
      bx1 = std::max(bx1, u + rad);
      by0 = std::min(by0, v - rad);
      by1 = std::max(by1, v + rad);
    }
  }
  parts_ = std::move(kept);
  if (parts_.empty()) return;
  constexpr double kBig = 1e6;
  x0_ = static_cast<int>(std::floor(std::clamp(bx0, -kBig, kBig)));
  x1_ = static_cast<int>(std::ceil(std::clamp(bx1, -kBig, kBig)));
  y0_ = static_cast<int>(std::floor(std::clamp(by0, -kBig, kBig)));
  y1_ = static_cast<int>(std::ceil(std::clamp(by1, -kBig, kBig)));
}

std::optional<InstrumentCaster::Hit> InstrumentCaster::cast(float dx, float dy, float exposure) const {
  const float len = std::sqrt(dx * dx + dy * dy + 1.0f);
  const Eigen::Vector3f rd(dx / len, dy / len, 1.0f / len);
  float best = std::numeric_limits<float>::infinity();
  const Capsule* hit = nullptr;
  Eigen::Vector3f n_best = Eigen::Vector3f::UnitZ();
  for (const Capsule& c : parts_) {
    Eigen::Vector3f n = Eigen::Vector3f::UnitZ();
    if (auto t = intersect_capsule(c, rd, n); t && *t < best) {
      best = *t;
      hit = &c;
      n_best = n;
    }
  }
  if (!hit) return std::nullopt;
  // Light and viewer at the camera: the half vector is the view vector, so a polished
  // cylinder shows a bright streak along the line of its axis nearest the camera.
  const float cosv = std::max(-n_best.dot(rd), 0.0f);
  const float c2 = cosv * cosv, c4 = c2 * c2, c8 = c4 * c4, c16 = c8 * c8, c32 = c16 * c16, c64 = c32 * c32;
  const float c256 = c64 * c64 * c64 * c64;
  const float gain = exposure / (best * best);
  const float radiance = gain * (hit->albedo * cosv + hit->specular * (0.12f * c16 + 0.5f * c64 + 1.8f * c256));
  return Hit{best * rd.z(), radiance};
}

}  // namespace qdslam::synth
