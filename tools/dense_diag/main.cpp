// qdslam-dense-diag: where do the densifier's per-pair depth errors and holes come from? Builds
// the same sparse map from ground-truth poses as qdslam-bench-dense, runs densify_pair() on a
// selection of neighbourhood-graph edges exactly as the Densifier does, and compares every
// match with the synthetic sequence's ground-truth depth of the reference keyframe. The error is
// reported in pixels along the epipolar line of the second image (what the matcher controls) and
// in mm, split by score, window texture, distance from the nearest seed, distance from the image
// border, proximity of invalid (specular / outside-view) pixels, depth discontinuities and the
// sub-pixel phase of the match (pixel locking). Coverage: the share of the reference pixels that
// the second keyframe sees (GT depth test) which got a match, and why the others did not.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.hpp"
#include "core/base/malloc_tuning.hpp"
#include "core/dense/densifier.hpp"
#include "core/dense/epipolar.hpp"
#include "core/dense/neighbourhood_graph.hpp"
#include "core/dense/plugin_registry.hpp"
#include "core/dense/window_texture.hpp"
#include "core/io/frame_source.hpp"
#include "core/mapping/landmark_creation.hpp"
#include "core/pipeline/system_config.hpp"
#include "core/tracking/frame_builder.hpp"
#include "tools/common/progress.hpp"

namespace fs = std::filesystem;
using namespace qdslam;

namespace {

struct Options {
  std::string dataset;
  int keyframe_stride = 5;
  int triangulation_neighbours = 2;
  int pairs = 8;
  std::string config;
  std::string matcher;
  std::string json;
  std::string dump;
  double tail_px = 0.5;
};

struct Keyframe {
  FrameDataPtr frame;
  SE3d T_w_c;
  cv::Mat depth;  // GT, mm, CV_32F
};

// Error statistics of one bin.
struct Bin {
  std::vector<double> err_px;  // signed, along the epipolar line
  std::vector<double> err_mm;  // signed depth error
  void add(double px, double mm) {
    err_px.push_back(px);
    err_mm.push_back(mm);
  }
};

double quantile_abs(const std::vector<double>& v, double q) {
  if (v.empty()) return 0.0;
  std::vector<double> a(v.size());
  std::transform(v.begin(), v.end(), a.begin(), [](double x) { return std::abs(x); });
  const auto k = static_cast<std::size_t>(std::min<double>(static_cast<double>(a.size() - 1), q * static_cast<double>(a.size())));
  std::nth_element(a.begin(), a.begin() + static_cast<std::ptrdiff_t>(k), a.end());
  return a[k];
}

nlohmann::json bin_json(const Bin& b, double tail_px, std::size_t total) {
  nlohmann::json j;
  const std::size_t n = b.err_px.size();
  j["matches"] = n;
  j["share"] = total ? static_cast<double>(n) / static_cast<double>(total) : 0.0;
  if (n == 0) return j;
  double s = 0, s2 = 0, m2 = 0;
  std::size_t tail = 0;
  for (std::size_t i = 0; i < n; ++i) {
    s += b.err_px[i];
    s2 += b.err_px[i] * b.err_px[i];
    m2 += b.err_mm[i] * b.err_mm[i];
    if (std::abs(b.err_px[i]) > tail_px) ++tail;
  }
  j["bias_px"] = s / static_cast<double>(n);
  j["rmse_px"] = std::sqrt(s2 / static_cast<double>(n));
  j["median_abs_px"] = quantile_abs(b.err_px, 0.5);
  j["p85_abs_px"] = quantile_abs(b.err_px, 0.85);
  j["rmse_mm"] = std::sqrt(m2 / static_cast<double>(n));
  j["median_abs_mm"] = quantile_abs(b.err_mm, 0.5);
  j["tail_share"] = static_cast<double>(tail) / static_cast<double>(n);
  return j;
}

// Bins by upper bounds: value v goes to the first bound >= v; names like "<=0.1".
struct Split {
  std::string name;
  std::vector<double> bounds;  // ascending; the last bin is "> bounds.back()"
  std::vector<Bin> bins;
  explicit Split(std::string n, std::vector<double> b) : name(std::move(n)), bounds(std::move(b)), bins(bounds.size() + 1) {}
  void add(double v, double px, double mm) {
    std::size_t i = 0;
    while (i < bounds.size() && v > bounds[i]) ++i;
    bins[i].add(px, mm);
  }
  nlohmann::json json(double tail_px, std::size_t total) const {
    nlohmann::json t = nlohmann::json::array();
    for (std::size_t i = 0; i < bins.size(); ++i) {
      char label[64];
      if (i < bounds.size())
        std::snprintf(label, sizeof label, "<=%g", bounds[i]);
      else
        std::snprintf(label, sizeof label, ">%g", bounds.back());
      nlohmann::json b = bin_json(bins[i], tail_px, total);
      b["bin"] = label;
      t.push_back(b);
    }
    return t;
  }
};

void print_split(const Split& s, double tail_px, std::size_t total) {
  std::printf("  by %s\n    %-10s %8s %6s %8s %8s %8s %8s %8s\n", s.name.c_str(), "bin", "matches", "share", "bias_px",
              "rmse_px", "med_px", "rmse_mm", "tail");
  for (const auto& b : s.json(tail_px, total)) {
    if (b["matches"].get<std::size_t>() == 0) {
      std::printf("    %-10s %8d\n", b["bin"].get<std::string>().c_str(), 0);
      continue;
    }
    std::printf("    %-10s %8zu %6.3f %8.3f %8.3f %8.3f %8.3f %8.3f\n", b["bin"].get<std::string>().c_str(),
                b["matches"].get<std::size_t>(), b["share"].get<double>(), b["bias_px"].get<double>(),
                b["rmse_px"].get<double>(), b["median_abs_px"].get<double>(), b["rmse_mm"].get<double>(),
                b["tail_share"].get<double>());
  }
}

// Pixel of the second image where a first-image pixel at depth z lands.
std::optional<Eigen::Vector2d> second_pixel(const PairGeometry& g, int x, int y, double z) {
  return g.project_second(g.point_first(x, y, z));
}

int run(const Options& o) {
  const SystemConfig config = o.config.empty() ? SystemConfig{} : load_system_config(o.config);
  DensifyConfig dcfg = config.densify;
  if (!o.matcher.empty()) dcfg.matcher = o.matcher;
  auto source = open_dataset(o.dataset, DatasetFormat::kSynth);
  const auto calib = source->calibration();
  if (!calib) throw IoError(o.dataset + ": the sequence has no calibration");
  const PinholeCamera camera(*calib);
  const FrameBuilder builder(config.preprocess, config.features, camera);
  const std::shared_ptr<const Matcher> matcher =
      PluginRegistry::instance().create_matcher(dcfg.matcher, MatcherSettings{dcfg.window}, dcfg.matcher_params);

  std::vector<Keyframe> kfs;
  tools::Progress reading(10);
  std::size_t index = 0;
  while (auto f = source->next()) {
    if (index++ % static_cast<std::size_t>(o.keyframe_stride) != 0) continue;
    if (!f->T_w_c_gt) throw IoError(o.dataset + ": frame " + f->name + " has no ground-truth pose");
    const fs::path dpath = fs::path(o.dataset) / "depth" / fs::path(f->name).filename();
    if (!fs::exists(dpath)) throw IoError(dpath.string() + ": no GT depth (generate the sequence with qdslam-synth --depth)");
    Keyframe k;
    k.frame = builder.build(f->image, f->index, f->timestamp, source->fov_mask());
    k.T_w_c = *f->T_w_c_gt;
    const cv::Mat d16 = cv::imread(dpath.string(), cv::IMREAD_UNCHANGED);
    if (d16.type() != CV_16UC1 || d16.size() != f->image.size())
      throw IoError(dpath.string() + ": not a 16-bit depth PNG of the frame's size");
    d16.convertTo(k.depth, CV_32F, 0.01);
    kfs.push_back(std::move(k));
    reading.update(kfs.size(), "qdslam-dense-diag: keyframe " + std::to_string(kfs.size()));
  }
  reading.done();
  if (kfs.size() < 2) throw InputError("fewer than two keyframes: lower --keyframe-stride");

  Map map;
  std::vector<KeyframeId> ids;
  for (const Keyframe& k : kfs) {
    const KeyframeId id = map.add_keyframe(k.frame, k.T_w_c);
    for (int n = 1; n <= o.triangulation_neighbours && static_cast<int>(ids.size()) - n >= 0; ++n)
      triangulate_pair(map, ids[ids.size() - static_cast<std::size_t>(n)], id, camera, config.mapping);
    map.update_covisibility(id);
    ids.push_back(id);
  }
  const MapSnapshotPtr snap = map.snapshot();
  const NeighbourhoodGraph graph = build_neighbourhood_graph(*snap, dcfg, camera);
  if (graph.edges.empty()) throw InputError("the neighbourhood graph has no edge");
  std::map<KeyframeId, std::size_t> kf_index;
  for (std::size_t i = 0; i < ids.size(); ++i) kf_index[ids[i]] = i;
  const auto rays = std::make_shared<const RayTable>(camera);

  // Evenly spread edges.
  std::vector<GraphEdge> chosen;
  const std::size_t want = std::min<std::size_t>(static_cast<std::size_t>(o.pairs), graph.edges.size());
  for (std::size_t i = 0; i < want; ++i) chosen.push_back(graph.edges[(2 * i + 1) * graph.edges.size() / (2 * want)]);

  Split by_score("score", {0.5, 0.7, 0.8, 0.9, 0.95, 0.98});
  Split by_texture("texture_std_px", {0.03, 0.05, 0.08, 0.12, 0.16, 0.2});
  Split by_seed("seed_distance_px", {0.5, 5, 20, 50, 100});
  Split by_border("border_distance_px", {20, 40, 80});
  Split by_invalid("invalid_distance_px", {10, 20, 40});
  Split by_edge("gt_depth_range_in_window_mm", {0.5, 1, 2, 5});
  Split by_phase("subpixel_phase", {0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9});
  Split by_source("source(0=seed,1=propagated)", {0});
  std::size_t total = 0;
  std::map<std::string, std::size_t> holes;
  std::size_t visible_total = 0, matched_visible = 0;
  nlohmann::json per_pair = nlohmann::json::array();

  for (const GraphEdge& e : chosen) {
    const Keyframe& A = kfs[kf_index.at(e.first)];
    const Keyframe& B = kfs[kf_index.at(e.second)];
    const auto* a = snap->keyframe(e.first);
    const auto* b = snap->keyframe(e.second);
    // Same input as the Densifier.
    const PairInput in = keyframe_pair_input(*snap, *a, *b, camera, rays, false);
    const PairResult r = densify_pair(in, dcfg, *matcher);
    const PairGeometry geo(camera, camera, in.T_second_first, rays, rays);
    const WindowTexture texture(a->frame->gray, dcfg.window, a->frame->valid_mask);
    const int W = camera.width(), H = camera.height(), radius = dcfg.window / 2;

    // Distance maps: from the seeds, from invalid pixels of the first image.
    cv::Mat not_seed(H, W, CV_8U, cv::Scalar(255)), seed_dist;
    for (std::size_t i = 0; i < r.seeds && i < r.samples.size(); ++i)
      not_seed.data[r.samples[i].pixel] = 0;
    cv::distanceTransform(not_seed, seed_dist, cv::DIST_L2, 3);
    cv::Mat invalid_dist;
    cv::distanceTransform(a->frame->valid_mask.empty() ? cv::Mat(H, W, CV_8U, cv::Scalar(255)) : a->frame->valid_mask,
                          invalid_dist, cv::DIST_L2, 3);
    cv::Mat dmin, dmax;
    const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(dcfg.window, dcfg.window));
    cv::erode(A.depth, dmin, kernel);
    cv::dilate(A.depth, dmax, kernel);

    std::vector<std::uint8_t> matched(static_cast<std::size_t>(W) * H, 0);
    Bin pair_bin;
    cv::Mat err_image = o.dump.empty() ? cv::Mat() : cv::Mat(H, W, CV_8UC3, cv::Scalar(0, 0, 0));
    for (std::size_t i = 0; i < r.samples.size(); ++i) {
      const DepthSample& s = r.samples[i];
      const int x = static_cast<int>(s.pixel % static_cast<std::uint32_t>(W)), y = static_cast<int>(s.pixel / static_cast<std::uint32_t>(W));
      matched[s.pixel] = 1;
      const float gt = A.depth.at<float>(y, x);
      if (!(gt > 0.0f)) continue;
      const auto p_est = second_pixel(geo, x, y, s.depth), p_gt = second_pixel(geo, x, y, gt);
      const auto line = geo.local_line(x, y, gt);
      if (!p_est || !p_gt || !line) continue;
      // Positive = the match lies nearer than the truth (further along the line's direction).
      const double err_px = line->direction.dot(*p_est - *p_gt);
      const double err_mm = s.depth - gt;
      ++total;
      pair_bin.add(err_px, err_mm);
      by_score.add(s.score, err_px, err_mm);
      by_texture.add(texture.disparity_std(x, y, line->direction), err_px, err_mm);
      by_seed.add(seed_dist.at<float>(y, x), err_px, err_mm);
      by_border.add(std::min({x, y, W - 1 - x, H - 1 - y}), err_px, err_mm);
      by_invalid.add(invalid_dist.at<float>(y, x), err_px, err_mm);
      by_edge.add(dmax.at<float>(y, x) - dmin.at<float>(y, x), err_px, err_mm);
      const bool horizontal = std::abs(line->direction.x()) >= std::abs(line->direction.y());
      const double c = horizontal ? p_est->x() : p_est->y();
      by_phase.add(c - std::floor(c), err_px, err_mm);
      by_source.add(i < r.seeds ? 0 : 1, err_px, err_mm);
      if (!err_image.empty()) {
        const double v = std::clamp(err_px / 1.0, -1.0, 1.0);
        err_image.at<cv::Vec3b>(y, x) = v > 0 ? cv::Vec3b(0, static_cast<std::uint8_t>(255 * (1 - v)), 255)
                                              : cv::Vec3b(255, static_cast<std::uint8_t>(255 * (1 + v)), 0);
      }
    }
    // Coverage: first pixels inside the usable area whose GT point the second keyframe sees.
    std::size_t visible = 0, hit = 0;
    for (int y = radius; y < H - radius; ++y)
      for (int x = radius; x < W - radius; ++x) {
        const float gt = A.depth.at<float>(y, x);
        if (!(gt > 0.0f)) continue;
        const auto p = second_pixel(geo, x, y, gt);
        if (!p) continue;
        const int u = static_cast<int>(std::lround(p->x())), v = static_cast<int>(std::lround(p->y()));
        if (u < radius || v < radius || u >= W - radius || v >= H - radius) continue;
        const Eigen::Vector3d pb = in.T_second_first * geo.point_first(x, y, gt);
        const float zb = B.depth.at<float>(v, u);
        if (!(zb > 0.0f) || std::abs(zb - pb.z()) > 0.01 * pb.z() + 0.3) continue;  // occluded in the second view
        ++visible;
        if (matched[static_cast<std::size_t>(y) * W + x]) {
          ++hit;
          continue;
        }
        const auto line = geo.local_line(x, y, gt);
        std::string why;
        if (!a->frame->valid_mask.empty() && a->frame->valid_mask.at<std::uint8_t>(y, x) == 0)
          why = "invalid in first (specular / outside view)";
        else if (!b->frame->valid_mask.empty() && b->frame->valid_mask.at<std::uint8_t>(v, u) == 0)
          why = "invalid in second at the GT match";
        else if (line && texture.disparity_std(x, y, line->direction) > dcfg.max_disparity_std_px)
          why = "textureless (texture test)";
        else
          why = "textured, not reached";
        ++holes[why];
        // Holes: magenta where the window is textured but propagation never got there, grey otherwise.
        if (!err_image.empty())
          err_image.at<cv::Vec3b>(y, x) = why == "textured, not reached" ? cv::Vec3b(255, 0, 255) : cv::Vec3b(60, 60, 60);
      }
    visible_total += visible;
    matched_visible += hit;
    nlohmann::json pj = bin_json(pair_bin, o.tail_px, pair_bin.err_px.size());
    pj["pair"] = {e.first, e.second};
    pj["alpha"] = e.alpha;
    pj["seeds"] = r.seeds;
    pj["feature_matches"] = r.feature_matches;
    pj["propagated"] = r.propagated;
    pj["coverage_of_visible"] = visible ? static_cast<double>(hit) / static_cast<double>(visible) : 0.0;
    pj["propagation_ms"] = r.propagation_ms;
    pj["summary"] = r.summary;
    per_pair.push_back(pj);
    std::fprintf(stderr, "pair %zu-%zu alpha %.3f: %zu seeds (%zu features) %zu propagated, coverage %.3f, rmse %.3f px, %.0f ms\n",
                 static_cast<std::size_t>(e.first), static_cast<std::size_t>(e.second), e.alpha, r.seeds, r.feature_matches,
                 r.propagated, pj["coverage_of_visible"].get<double>(), pj.value("rmse_px", 0.0), r.propagation_ms);
    if (!err_image.empty()) {
      fs::create_directories(o.dump);
      cv::imwrite((fs::path(o.dump) / ("err_" + std::to_string(e.first) + "_" + std::to_string(e.second) + ".png")).string(), err_image);
      cv::imwrite((fs::path(o.dump) / ("gray_" + std::to_string(e.first) + ".png")).string(), a->frame->gray);
    }
  }

  Bin all;
  for (const auto& b : by_source.bins)
    for (std::size_t i = 0; i < b.err_px.size(); ++i) all.add(b.err_px[i], b.err_mm[i]);
  nlohmann::json j;
  j["dataset"] = o.dataset;
  j["matcher"] = dcfg.matcher;
  j["graph_edges"] = graph.edges.size();
  j["pairs"] = per_pair;
  j["all"] = bin_json(all, o.tail_px, total);
  j["coverage_of_visible"] = visible_total ? static_cast<double>(matched_visible) / static_cast<double>(visible_total) : 0.0;
  nlohmann::json hj;
  for (const auto& [k, v] : holes) hj[k] = visible_total ? static_cast<double>(v) / static_cast<double>(visible_total) : 0.0;
  j["holes_share_of_visible"] = hj;
  for (const Split* s : {&by_score, &by_texture, &by_seed, &by_border, &by_invalid, &by_edge, &by_phase, &by_source})
    j["by_" + s->name.substr(0, s->name.find('('))] = s->json(o.tail_px, total);

  std::printf("%zu matches over %zu pairs: bias %.3f px, rmse %.3f px, median %.3f px, p85 %.3f px, rmse %.3f mm, tail(>%.2f px) %.3f\n",
              total, chosen.size(), j["all"].value("bias_px", 0.0), j["all"].value("rmse_px", 0.0),
              j["all"].value("median_abs_px", 0.0), j["all"].value("p85_abs_px", 0.0), j["all"].value("rmse_mm", 0.0), o.tail_px,
              j["all"].value("tail_share", 0.0));
  std::printf("coverage of the reference pixels the second keyframe sees: %.3f; holes:", j["coverage_of_visible"].get<double>());
  for (const auto& [k, v] : hj.items()) std::printf(" %s %.3f;", k.c_str(), v.get<double>());
  std::printf("\n");
  for (const Split* s : {&by_source, &by_score, &by_texture, &by_seed, &by_border, &by_invalid, &by_edge, &by_phase})
    print_split(*s, o.tail_px, total);
  if (!o.json.empty()) {
    std::ofstream f(o.json);
    if (!(f << j.dump(2) << "\n")) throw IoError(o.json + ": cannot write");
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  qdslam::keep_freed_memory_for_reuse();  // per-pair buffers are reused, not faulted in again
  Options o;
  CLI::App app{"qdslam-dense-diag: per-pair densification error and coverage against a synthetic sequence's GT depth"};
  app.add_option("--dataset", o.dataset, "qdslam-synth folder generated with --depth")->required();
  app.add_option("--keyframe-stride", o.keyframe_stride, "one keyframe every N frames")->check(CLI::Range(1, 1000))->capture_default_str();
  app.add_option("--triangulation-neighbours", o.triangulation_neighbours, "previous keyframes each new one triangulates with")
      ->check(CLI::Range(1, 20))
      ->capture_default_str();
  app.add_option("--pairs", o.pairs, "graph edges analysed, spread over the sequence")->check(CLI::Range(1, 10000))->capture_default_str();
  app.add_option("--config", o.config, "system config YAML");
  app.add_option("--matcher", o.matcher, "matcher plugin (default: the config's densify.matcher)");
  app.add_option("--tail", o.tail_px, "errors above this (px) count as the tail")->check(CLI::Range(0.0, 100.0))->capture_default_str();
  app.add_option("--json", o.json, "write the full report (JSON)");
  app.add_option("--dump", o.dump, "write per-pair error images (PNG) into this folder");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(o);
  } catch (const Error& e) {
    std::cerr << "qdslam-dense-diag: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "qdslam-dense-diag: unexpected error: " << e.what() << "\n";
    return 1;
  }
}
