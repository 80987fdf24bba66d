// Surgical instruments of the synthetic laparoscopy scene: a grey metallic shaft entering
// through a trocar in the abdominal wall and a pair of grasper jaws at its tip, built from
// capsules (ray casting them is exact and cheap), and their shading under the light at the
// camera tip (dull grey diffuse plus a strong metallic highlight along the shaft).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

namespace qdslam::synth {

// A segment a-b swept by a sphere of the given radius.
struct Capsule {
  Eigen::Vector3f a = Eigen::Vector3f::Zero(), b = Eigen::Vector3f::Zero();
  float radius = 1.0f;
  float albedo = 0.2f;    // linear grey
  float specular = 1.0f;  // scales the metallic highlight
};

struct Instrument {
  std::vector<Capsule> parts;  // world frame, mm
};

// Shaft from the port to the tip and two jaws opened by `opening` radians around an axis
// perpendicular to the shaft, rolled by `roll` radians.
Instrument make_grasper(const Eigen::Vector3d& port, const Eigen::Vector3d& tip, double opening, double roll);

// The instrument parts in the camera frame, with their projected bounding boxes, for casting
// camera rays (dx, dy, 1) at them.
class InstrumentCaster {
 public:
  // parts_c: capsules in the camera frame. The bounding box is in the pinhole image of
  // (fx, fy, cx, cy); margin_px widens it (distortion moves pixels by less than this).
  InstrumentCaster(std::vector<Capsule> parts_c, double fx, double fy, double cx, double cy, double margin_px);

  bool empty() const { return parts_.empty(); }
  // Pinhole pixel box that holds every ray that can hit; empty (x0 > x1) when none can.
  int x0() const { return x0_; }
  int x1() const { return x1_; }
  int y0() const { return y0_; }
  int y1() const { return y1_; }

  // Nearest hit of the ray (dx, dy, 1): its z (mm) and linear radiance (grey) for a light at
  // the camera with the given exposure (radiance = exposure * ... / r^2).
  struct Hit {
    float z;
    float radiance;
  };
  std::optional<Hit> cast(float dx, float dy, float exposure) const;

 private:
  std::vector<Capsule> parts_;
  int x0_ = 1, x1_ = 0, y0_ = 1, y1_ = 0;
};

}  // namespace qdslam::synth
