// qdslam-vocab's commands and the image handling they share.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace qdslam::vocab {

// Images of the inputs, sorted by name within each input: a folder holding frames/ (a
// qdslam-synth output) contributes frames/*, any other folder its own images; files whose
// name contains "mask" are left out.
std::vector<std::filesystem::path> list_images(const std::vector<std::string>& inputs);

struct TrainCommand {
  std::vector<std::string> inputs;
  std::string output;
  int branching = 8;
  int levels = 5;
  std::uint64_t seed = 1;
  int max_iterations = 10;
  int max_images = 0;                     // 0 = all; else evenly spaced over the list
  std::size_t max_descriptors = 1000000;  // evenly thinned per image beyond this
};
int run_train(const TrainCommand& c);

int run_info(const std::string& file);

struct BenchCommand {
  std::string vocabulary;
  std::string frames;  // folder of a sequence's frames
  std::string
      calibration;   // camera file for the tracker's FrameBuilder (read_calibration); empty = from the image size
  std::string mask;  // field-of-view mask; empty = a *mask* image in the frames folder if there is one
  int keyframe_step = 10;
  int synthetic_keyframes = 1000;  // database size for the query timing
  double rotate_queries = 0.0;     // degrees: the query frames are rotated about the image centre (camera roll)
};
int run_bench(const BenchCommand& c);

}  // namespace qdslam::vocab
