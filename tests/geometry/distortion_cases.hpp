// Distortion sets and the laparoscope-like intrinsics shared by the camera tests.
#pragma once

#include <array>
#include <ostream>
#include <string>
#include <vector>

#include "core/geometry/camera.hpp"

namespace qdslam::testing {

struct DistortionCase {
  std::string name;
  std::array<double, 5> dist;  // k1 k2 p1 p2 k3
};
// Names the case in gtest's parameterised test output.
inline void PrintTo(const DistortionCase& c, std::ostream* os) { *os << c.name; }

inline std::vector<DistortionCase> distortion_cases() {
  return {
      {"none", {0, 0, 0, 0, 0}},
      {"mild", {0.08, -0.03, 0.0008, -0.0012, 0.004}},
      {"strong_barrel", {-0.35, 0.15, 0, 0, 0}},
      {"strong_barrel_tangential", {-0.35, 0.15, 0.0025, -0.0015, -0.02}},
      {"pincushion", {0.22, 0.06, -0.001, 0.002, 0.01}},
  };
}

// A wide-angle laparoscope-like camera: the image corners are ~1 normalised unit off axis.
inline CameraIntrinsics laparoscope(const std::array<double, 5>& dist) {
  CameraIntrinsics k;
  k.width = 640;
  k.height = 480;
  k.fx = 420.0;
  k.fy = 418.5;
  k.cx = 321.7;
  k.cy = 238.2;
  k.dist = dist;
  return k;
}

}  // namespace qdslam::testing
