// Helpers shared by the generator's output tests: a small, quickly rendered sequence's settings, a
// fresh scratch folder per test process and a whole file read as bytes (for byte-identity checks).
#pragma once

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "tools/synth/synth_config.hpp"

namespace qdslam::synth::test {

// A sequence of `frames` frames of width x height into `dir`, on a coarse mesh (1 mm) and texel
// (0.25 mm) so that it renders in a fraction of a second; every other setting at its default.
inline SynthConfig small_config(const std::filesystem::path& dir, int width, int height, int frames) {
  SynthConfig c;
  c.output = dir.string();
  c.width = width;
  c.height = height;
  c.frames = frames;
  c.mesh_spacing = 1.0;
  c.texel = 0.25;
  return c;
}

// <temp>/qdslam_synth_<name>_<pid>, removed first if it exists.
inline std::filesystem::path temp_dir(const std::string& name) {
  const std::filesystem::path p =
      std::filesystem::temp_directory_path() / ("qdslam_synth_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  return p;
}

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

}  // namespace qdslam::synth::test
