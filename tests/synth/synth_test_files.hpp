// File helpers shared by the generator's output tests: a fresh scratch folder per test process and
// a whole file read as bytes (for byte-identity checks).
#pragma once

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace qdslam::synth::test {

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
