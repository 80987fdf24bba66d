// The small synthetic sweep the SLAM integration suites map: 320×240 at the generator's defaults,
// seed 7, so that a suite's fixture states only what it changes (length, events).
#pragma once

#include <string>

#include "tools/synth/sequence.hpp"

namespace qdslam::testing {

inline synth::SynthConfig small_sweep(const std::string& output, int frames, const std::string& command_line) {
  synth::SynthConfig c;
  c.output = output;
  c.width = 320;
  c.height = 240;
  c.frames = frames;
  c.seed = 7;
  c.command_line = command_line;
  return c;
}

}  // namespace qdslam::testing
