// qdslam-postprocess: runs the post-processing stage (§II-F: outlier filter, then denoiser, both
// plugins) on a cloud file and reports what it did and how long each step took. It is also the
// post-processing benchmark: --noise / --outliers perturb a clean cloud (e.g. qdslam-depth2cloud
// of a synthetic sequence) reproducibly, --repeat keeps the fastest of several runs, --threads
// bounds the TBB workers, --tile / --halo post-process in tiles as DenseStage does (TiledPostProcessor).
#include <tbb/global_control.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

#include "core/base/error.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/dense/postprocess.hpp"
#include "core/io/pcd.hpp"
#include "core/io/ply.hpp"
#include "core/pipeline/system_config.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

std::string extension_of(const std::string& path) {
  std::string e = fs::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

PointCloud read_cloud(const std::string& path) {
  const std::string e = extension_of(path);
  if (e == ".ply") return read_ply_cloud(path);
  if (e == ".pcd") return read_pcd(path);
  throw IoError("'" + path + "': unknown cloud format (expected .ply or .pcd)");
}

void write_cloud(const std::string& path, const PointCloud& cloud, bool ascii) {
  const std::string e = extension_of(path);
  if (e == ".ply") return write_ply(path, cloud, ascii ? PlyFormat::kAscii : PlyFormat::kBinary);
  if (e == ".pcd") return write_pcd(path, cloud, ascii ? PcdFormat::kAscii : PcdFormat::kBinary);
  throw IoError("'" + path + "': unknown cloud format (expected .ply or .pcd)");
}

bool accepts(const PluginInfo& info, const std::string& key) {
  return std::any_of(info.parameters.begin(), info.parameters.end(), [&](const auto& p) { return p.name == key; });
}

// "outlier_filter.key=value", "denoiser.key=value", or "key=value" for whichever selected plugin
// takes that key.
void apply_param(const std::string& text, PostprocessConfig& pc, const PluginRegistry& registry) {
  const std::size_t eq = text.find('=');
  if (eq == std::string::npos || eq == 0) {
    throw ConfigError("--param '" + text + "': expected key=value (or outlier_filter.key=value / denoiser.key=value)");
  }
  std::string key = text.substr(0, eq);
  const std::string value = text.substr(eq + 1);
  for (const auto& [prefix, target] : {std::pair{std::string("outlier_filter."), &pc.outlier_filter_params},
                                       std::pair{std::string("denoiser."), &pc.denoiser_params}}) {
    if (key.rfind(prefix, 0) == 0) {
      (*target)[key.substr(prefix.size())] = value;
      return;
    }
  }
  const PluginInfo filter = registry.info(pc.outlier_filter, PluginKind::kOutlierFilter);
  const PluginInfo denoiser = registry.info(pc.denoiser, PluginKind::kDenoiser);
  const bool f = accepts(filter, key), d = accepts(denoiser, key);
  if (f && d) {
    throw ConfigError("--param '" + text + "': both '" + filter.name + "' and '" + denoiser.name + "' take '" + key +
                      "'; write outlier_filter." + key + " or denoiser." + key);
  }
  if (!f && !d) {
    throw ConfigError("--param '" + text + "': neither outlier filter '" + filter.name + "' nor denoiser '" +
                      denoiser.name + "' takes '" + key + "' (qdslam-plugins lists the parameters)");
  }
  (f ? pc.outlier_filter_params : pc.denoiser_params)[key] = value;
}

// Gaussian noise along random directions on every point, and a share of points thrown off the
// surface by up to `outlier_range`: a clean cloud made to look like a densification result.
void perturb(PointCloud& cloud, double noise, double outliers, double outlier_range, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> gauss(0.0f, static_cast<float>(noise));
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  std::uniform_real_distribution<double> pick(0.0, 1.0);
  const float range = static_cast<float>(outlier_range);
  for (auto& p : cloud.points) {
    if (noise > 0.0) p += Eigen::Vector3f(gauss(rng), gauss(rng), gauss(rng));
    if (outliers > 0.0 && pick(rng) < outliers) p += range * Eigen::Vector3f(uniform(rng), uniform(rng), uniform(rng));
  }
}

nlohmann::json to_json(const PostprocessStats& s) {
  return {{"outlier_filter", s.outlier_filter},
          {"denoiser", s.denoiser},
          {"input_points", s.input_points},
          {"non_finite_removed", s.non_finite_removed},
          {"outliers_removed", s.outliers_removed},
          {"output_points", s.output_points},
          {"graph_k", s.graph_k},
          {"graph_ms", s.graph_ms},
          {"outlier_ms", s.outlier_ms},
          {"restrict_ms", s.restrict_ms},
          {"denoise_ms", s.denoise_ms},
          {"total_ms", s.total_ms},
          {"tiles", s.tiles},
          {"tiles_processed", s.tiles_processed},
          {"tile_points", s.tile_points},
          {"tiling_ms", s.tiling_ms},
          {"assemble_ms", s.assemble_ms}};
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // cloud-sized buffers are reused, not faulted in again
  CLI::App app{
      "Post-process a point cloud (outlier filter + denoiser plugins, paper §II-F) and report the timings. "
      "Plugin names and parameters: qdslam-plugins."};
  std::string input, output, config_path, filter_name, denoiser_name;
  std::vector<std::string> params;
  std::optional<int> kappa, eta;
  std::optional<double> rho;
  double noise = 0.0, outliers = 0.0, outlier_range = 10.0;
  unsigned seed = 1;
  int repeat = 1, threads = 0;
  double tile = 0.0, halo = 0.0;
  bool json = false, ascii = false;
  app.add_option("--input,-i", input, "input cloud (.ply or .pcd)")->required();
  app.add_option("--output,-o", output, "write the result here (.ply or .pcd); omit to only time it");
  app.add_option("--config", config_path, "qdslam config file; its postprocess section is used (default: Table I)");
  app.add_option("--outlier-filter", filter_name, "outlier filter plugin (none = off); replaces the config's");
  app.add_option("--denoiser", denoiser_name, "denoiser plugin (none = off); replaces the config's");
  app.add_option("--param", params,
                 "plugin parameter key=value (outlier_filter.key=value / denoiser.key=value when both take it)");
  app.add_option("--kappa", kappa, "kappa: neighbours of the outlier statistic");
  app.add_option("--rho", rho, "rho: outlier threshold in standard deviations");
  app.add_option("--eta", eta, "eta: neighbours of the denoiser's plane fit");
  app.add_option("--noise", noise, "add Gaussian noise of this sigma (cloud units) to every coordinate first")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--outliers", outliers, "throw this share of the points off the surface first [0, 1]")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--outlier-range", outlier_range, "outliers move up to this far per axis (cloud units)")
      ->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--seed", seed, "seed of --noise / --outliers")->capture_default_str();
  app.add_option("--repeat", repeat, "run this many times, report the fastest")->capture_default_str()->check(CLI::Range(1, 100));
  app.add_option("--threads", threads, "TBB worker threads, 0 = all cores (PCL's MLS: its 'threads' param)")
      ->capture_default_str()->check(CLI::Range(0, 256));
  app.add_flag("--json", json, "print the statistics as JSON on stdout");
  app.add_flag("--ascii", ascii, "write ASCII PLY / PCD");
  app.add_option("--tile", tile,
                 "post-process in cubic tiles of this edge (cloud units), as DenseStage does; 0 = whole cloud")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--halo", halo, "with --tile: points within this distance of a tile are read with it (cloud units)")
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  try {
    const SystemConfig system = config_path.empty() ? SystemConfig{} : load_system_config(config_path);
    PostprocessConfig pc = system.postprocess;
    // A config's *_params belong to the plugin it names: a different plugin starts without them.
    if (!filter_name.empty() && filter_name != pc.outlier_filter) {
      pc.outlier_filter = filter_name;
      pc.outlier_filter_params.clear();
    }
    if (!denoiser_name.empty() && denoiser_name != pc.denoiser) {
      pc.denoiser = denoiser_name;
      pc.denoiser_params.clear();
    }
    if (kappa) pc.kappa = *kappa;
    if (rho) pc.rho = *rho;
    if (eta) pc.eta = *eta;
    validate_config(pc);
    PluginRegistry& registry = PluginRegistry::instance();
    for (const auto& p : params) apply_param(p, pc, registry);

    PointCloud cloud = read_cloud(input);
    if (noise > 0.0 || outliers > 0.0) perturb(cloud, noise, outliers, outlier_range, seed);
    std::optional<tbb::global_control> limit;
    if (threads > 0) limit.emplace(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));

    const PostProcessor processor(pc, registry);
    std::optional<TiledPostProcessor> tiled;
    if (tile > 0.0) tiled.emplace(processor, tile, halo);
    std::cerr << "qdslam-postprocess: " << cloud.size() << " points, " << pc.outlier_filter << " (kappa " << pc.kappa
              << ", rho " << pc.rho << ") + " << pc.denoiser << " (eta " << pc.eta << ")\n";
    PointCloud result;
    PostprocessStats best;
    double best_cpu_ms = 0.0;
    for (int r = 0; r < repeat; ++r) {
      PostprocessStats stats;
      // Process CPU time (all threads) as well: on a shared machine it varies less than wall time.
      const std::clock_t c0 = std::clock();
      if (tiled) tiled->reset();  // every run from scratch
      PointCloud out = tiled ? tiled->update(cloud, &stats) : processor.process(cloud, &stats);
      const double cpu_ms = 1000.0 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      if (repeat > 1) std::cerr << "  run " << r + 1 << "/" << repeat << ": " << stats.total_ms << " ms (cpu " << cpu_ms << " ms)\n";
      if (r == 0 || stats.total_ms < best.total_ms) {
        best = stats;
        best_cpu_ms = cpu_ms;
        result = std::move(out);
      }
    }
    if (!output.empty()) write_cloud(output, result, ascii);
    if (json) {
      nlohmann::json j = to_json(best);
      j["input"] = input;
      j["output"] = output;
      j["kappa"] = pc.kappa;
      j["rho"] = pc.rho;
      j["eta"] = pc.eta;
      j["outlier_filter_params"] = pc.outlier_filter_params;
      j["denoiser_params"] = pc.denoiser_params;
      j["runs"] = repeat;
      j["cpu_ms"] = best_cpu_ms;
      std::cout << j.dump(2) << "\n";
    } else {
      std::cout << "points: " << best.input_points << " in, " << best.non_finite_removed << " non-finite, "
                << best.outliers_removed << " outliers removed, " << best.output_points << " out\n"
                << "kNN graph (k = " << best.graph_k << "): " << best.graph_ms << " ms\n"
                << best.outlier_filter << ": " << best.outlier_ms << " ms\n"
                << "kept-point graph: " << best.restrict_ms << " ms\n"
                << best.denoiser << ": " << best.denoise_ms << " ms\n"
                << (tiled ? std::to_string(best.tiles) + " tiles, " + std::to_string(best.tile_points) +
                                " points read with the halos (thread-time sums above)\n"
                          : std::string())
                << "total: " << best.total_ms << " ms"
                << (repeat > 1 ? " (fastest of " + std::to_string(repeat) + ")" : "") << ", cpu " << best_cpu_ms
                << " ms\n";
      if (!output.empty()) std::cout << "wrote " << output << "\n";
    }
  } catch (const Error& e) {
    std::cerr << "qdslam-postprocess: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
