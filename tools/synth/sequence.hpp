// Generates a whole synthetic laparoscopy sequence: scene, texture, sweep, rendering of every
// frame and all ground-truth files.
#pragma once

#include <ostream>

#include "tools/synth/synth_config.hpp"

namespace qdslam::synth {

struct SynthSummary {
  int frames = 0;
  double seconds = 0.0;
  std::size_t seen_vertices = 0;
  std::size_t total_vertices = 0;
};

// Validates the config, then writes the sequence to config.output. Progress goes to
// `progress` when it is not null. Throws ConfigError / IoError.
SynthSummary generate_sequence(const SynthConfig& config, std::ostream* progress);

}  // namespace qdslam::synth
