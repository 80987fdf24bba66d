// qdslam-vocab: trains the ORB place-recognition vocabulary from image folders or qdslam-synth
// outputs, prints a vocabulary file's shape (--info), and benchmarks one on a sequence (bench).
#include <CLI/CLI.hpp>
#include <cstdio>

#include "commands.hpp"
#include "core/base/error.hpp"

using namespace qdslam;

int main(int argc, char** argv) {
  CLI::App app{"qdslam-vocab: bag-of-binary-words vocabulary for ORB place recognition (docs/place_recognition.md)"};
  app.require_subcommand(0, 1);

  vocab::TrainCommand t;
  std::string info;
  app.add_option("inputs", t.inputs,
                 "training inputs: folders of images, or qdslam-synth outputs (their frames/ are used)");
  app.add_option("-o,--output", t.output, "vocabulary file to write (.qdvoc)");
  app.add_option("--k,--branching", t.branching, "children per tree node")
      ->check(CLI::Range(2, 64))
      ->capture_default_str();
  app.add_option("--levels,-L", t.levels, "depth of the tree (words: at most k^L)")
      ->check(CLI::Range(1, 12))
      ->capture_default_str();
  app.add_option("--seed", t.seed, "seed of the k-means++ seeding")->capture_default_str();
  app.add_option("--iterations", t.max_iterations, "k-medians iterations per node at most")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  app.add_option("--max-images", t.max_images, "use at most this many images, evenly spaced over the inputs (0 = all)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--max-descriptors", t.max_descriptors, "thin every image's descriptors evenly beyond this total")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--info", info, "print the shape of this vocabulary file and exit");

  vocab::BenchCommand b;
  CLI::App* bench = app.add_subcommand("bench", "load / transform / query times and a recognition check on a sequence");
  bench->add_option("--vocabulary,-v", b.vocabulary, "vocabulary file (.qdvoc)")->required();
  bench->add_option("--frames", b.frames, "folder of the sequence's frames (sorted by name = in time)")->required();
  bench->add_option("--calibration", b.calibration,
                    "camera file (OpenCV / ROS camera_info YAML); default: from the image size");
  bench->add_option("--mask", b.mask, "field-of-view mask; default: an image named *mask* in the frames folder");
  bench->add_option("--keyframe-step", b.keyframe_step, "every n-th frame is a keyframe")
      ->check(CLI::Range(2, 1000))
      ->capture_default_str();
  bench
      ->add_option("--rotate-queries", b.rotate_queries,
                   "rotate the query frames by this many degrees about the image centre (camera roll; 0 = off)")
      ->check(CLI::Range(-180.0, 180.0))
      ->capture_default_str();
  bench->add_option("--timing-keyframes", b.synthetic_keyframes, "database size for the query timing")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();

  CLI11_PARSE(app, argc, argv);
  try {
    if (*bench) return vocab::run_bench(b);
    if (!info.empty()) return vocab::run_info(info);
    if (t.inputs.empty() || t.output.empty()) {
      std::fprintf(stderr, "qdslam-vocab: training needs inputs and --output (or --info FILE, or bench); see --help\n");
      return 2;
    }
    return vocab::run_train(t);
  } catch (const Error& e) {
    std::fprintf(stderr, "qdslam-vocab: %s\n", e.what());
    return 1;
  }
}
