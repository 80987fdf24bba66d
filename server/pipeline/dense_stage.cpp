// DenseStage (see dense_stage.hpp).
#include "server/pipeline/dense_stage.hpp"

#include <chrono>

#include "core/base/log.hpp"

namespace qdslam::server {
namespace {

std::shared_ptr<const Matcher> make_matcher(PluginRegistry& registry, const DensifyConfig& c) {
  MatcherSettings settings;
  settings.window = c.window;
  return registry.create_matcher(c.matcher, settings, c.matcher_params);
}

double ms_between(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

template <class T>
bool same_yaml(const T& a, const T& b) {
  return config_to_yaml(a) == config_to_yaml(b);
}

}  // namespace

DenseStage::DenseStage(const SystemConfig& config, const PinholeCamera& camera, PluginRegistry& registry)
    : registry_(registry), config_(config), camera_(camera) {
  densifier_ = std::make_shared<Densifier>(config.densify, camera, make_matcher(registry, config.densify));
  postprocessor_ = std::make_shared<PostProcessor>(config.postprocess, registry);
}

// The pointer is copied under the lock and used outside it, so that a slow call (fusion of a large
// cloud) never holds up add_snapshot() on the mapping thread.
std::shared_ptr<Densifier> DenseStage::densifier() const {
  std::lock_guard lock(mutex_);
  return densifier_;
}

DenseStage::~DenseStage() = default;

void DenseStage::add_snapshot(MapSnapshotPtr snapshot, bool even_if_inactive) {
  if (!snapshot || (!active_ && !even_if_inactive)) return;
  densifier()->add_snapshot(std::move(snapshot));
}

DenseResult DenseStage::finish() {
  std::lock_guard finish_lock(finish_mutex_);
  std::shared_ptr<Densifier> d;
  std::shared_ptr<const PostProcessor> post;
  {
    std::lock_guard lock(mutex_);
    d = densifier_;
    post = postprocessor_;
  }
  DenseResult r;
  const auto t0 = std::chrono::steady_clock::now();
  PointCloud fused = d->finish();
  const auto t1 = std::chrono::steady_clock::now();
  r.densify = d->stats();
  auto cloud = std::make_shared<PointCloud>(post->process(fused, &r.postprocess));
  const auto t2 = std::chrono::steady_clock::now();
  r.finish_ms = ms_between(t0, t1);
  r.postprocess_ms = ms_between(t1, t2);
  r.cloud = cloud;
  std::lock_guard lock(mutex_);
  final_ = cloud;
  last_post_ = r.postprocess;
  return r;
}

std::shared_ptr<const PointCloud> DenseStage::final_cloud() const {
  std::lock_guard lock(mutex_);
  return final_;
}

PointCloud DenseStage::current_cloud() const { return densifier()->cloud(); }

DensifyStats DenseStage::stats() const { return densifier()->stats(); }

PostprocessStats DenseStage::last_postprocess() const {
  std::lock_guard lock(mutex_);
  return last_post_;
}

void DenseStage::reset() {
  std::lock_guard finish_lock(finish_mutex_);
  DensifyConfig c;
  {
    std::lock_guard lock(mutex_);
    c = config_.densify;
  }
  // A fresh densifier also picks up densify settings changed by SIGHUP since the start; the old
  // one is destroyed (its background pairs cancelled) outside the lock.
  auto fresh = std::make_shared<Densifier>(c, camera_, make_matcher(registry_, c));
  std::shared_ptr<Densifier> old;
  {
    std::lock_guard lock(mutex_);
    old = std::move(densifier_);
    densifier_ = std::move(fresh);
    final_.reset();
    last_post_ = {};
  }
}

void DenseStage::set_matcher(const std::string& name) {
  std::lock_guard lock(mutex_);
  DensifyConfig c = config_.densify;
  c.matcher = name;
  if (name != config_.densify.matcher) c.matcher_params.clear();  // another plugin's parameters do not carry over
  densifier_->set_matcher(make_matcher(registry_, c));
  config_.densify = c;
}

void DenseStage::set_denoiser(const std::string& name) {
  std::lock_guard lock(mutex_);
  const PluginParams params =
      name == config_.postprocess.denoiser ? config_.postprocess.denoiser_params : PluginParams{};
  // PostProcessor::set_denoiser keeps the old stage on error; a running process() is not disturbed.
  postprocessor_->set_denoiser(name, params);
  config_.postprocess.denoiser = name;
  config_.postprocess.denoiser_params = params;
}

std::string DenseStage::reload(const SystemConfig& fresh) {
  std::lock_guard lock(mutex_);
  std::string msg;
  if (fresh.densify.matcher != config_.densify.matcher ||
      fresh.densify.matcher_params != config_.densify.matcher_params ||
      fresh.densify.window != config_.densify.window) {
    densifier_->set_matcher(make_matcher(registry_, fresh.densify));
    msg += "matcher '" + fresh.densify.matcher + "' for new pairs";
  }
  if (!same_yaml(fresh.postprocess, config_.postprocess)) {
    postprocessor_ = std::make_shared<PostProcessor>(fresh.postprocess, registry_);
    msg += std::string(msg.empty() ? "" : ", ") + "post-processing (outlier filter '" +
           fresh.postprocess.outlier_filter + "', denoiser '" + fresh.postprocess.denoiser + "')";
  }
  DensifyConfig rest_new = fresh.densify, rest_old = config_.densify;
  rest_new.matcher = rest_old.matcher;
  rest_new.matcher_params = rest_old.matcher_params;
  rest_new.window = rest_old.window;
  rest_new.enabled = rest_old.enabled;
  if (!same_yaml(rest_new, rest_old))
    msg += std::string(msg.empty() ? "" : ", ") + "other densify settings at the next reset";
  const bool enabled = config_.densify.enabled;
  config_.densify = fresh.densify;
  config_.densify.enabled = enabled;
  config_.postprocess = fresh.postprocess;
  return msg.empty() ? "densification unchanged" : msg;
}

std::string DenseStage::matcher() const {
  std::lock_guard lock(mutex_);
  return config_.densify.matcher;
}

std::string DenseStage::denoiser() const {
  std::lock_guard lock(mutex_);
  return config_.postprocess.denoiser;
}

}  // namespace qdslam::server
