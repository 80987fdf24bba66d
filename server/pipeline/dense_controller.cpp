// DenseController (see dense_stage.hpp): the server's thread-safe wrapper of qdslam::DenseStage.
#include "server/pipeline/dense_controller.hpp"

namespace qdslam::server {
namespace {

template <class T>
bool same_yaml(const T& a, const T& b) {
  return config_to_yaml(a) == config_to_yaml(b);
}

}  // namespace

DenseController::DenseController(const DenseSettings& config, const PinholeCamera& camera, PluginRegistry& registry)
    : registry_(registry), config_(config), camera_(camera) {
  config_.densify.enabled = true;  // the server makes this object only when densification is on
  stage_ = std::make_shared<qdslam::DenseStage>(config_, camera_, registry_);
}

// The pointer is copied under the lock and used outside it, so that a slow call (fusion of a large
// cloud) never holds up add_snapshot() on the mapping thread.
std::shared_ptr<qdslam::DenseStage> DenseController::stage() const {
  std::lock_guard lock(mutex_);
  return stage_;
}

DenseController::~DenseController() = default;

void DenseController::add_snapshot(MapSnapshotPtr snapshot, bool even_if_inactive) {
  if (!snapshot || (!active_ && !even_if_inactive)) return;
  stage()->add_snapshot(std::move(snapshot));
}

DenseResult DenseController::finish() {
  std::lock_guard finish_lock(finish_mutex_);
  DenseResult r;
  r.started = std::chrono::steady_clock::now();
  const auto s = stage();
  DenseStageReport report;
  auto cloud = std::make_shared<const PointCloud>(s->finish(nullptr, &report));
  r.cloud = cloud;
  r.densify = report.densify;
  r.postprocess = report.postprocess;
  r.finish_ms = report.finish_ms;
  r.postprocess_ms = report.postprocess_ms;
  r.postprocess_error = report.postprocess_error;
  std::lock_guard lock(mutex_);
  final_ = cloud;
  last_finish_ = r;
  last_finish_.cloud.reset();
  return r;
}

DenseResult DenseController::last_finish() const {
  std::lock_guard lock(mutex_);
  return last_finish_;
}

DenseStageReport DenseController::check_quality(const PointCloud& cloud) const {
  DenseStageReport r;
  stage()->check_quality(cloud, r);
  return r;
}

std::shared_ptr<const PointCloud> DenseController::final_cloud() const {
  std::lock_guard lock(mutex_);
  return final_;
}

PointCloud DenseController::current_cloud() const { return stage()->current(); }

bool DenseController::publish_progress(std::uint64_t& version,
                                       const std::function<void(std::shared_ptr<const PointCloud>)>& publish) {
  std::unique_lock finish_lock(finish_mutex_, std::try_to_lock);
  if (!finish_lock.owns_lock()) return false;  // finish() or reset() in progress
  {
    std::lock_guard lock(mutex_);
    if (final_) return false;
  }
  const DenseStage::Progress p = stage()->progress();
  if (!p.cloud || p.version == version) return false;
  version = p.version;
  publish(p.cloud);
  return true;
}

DensifyStats DenseController::stats() const { return stage()->stats(); }

PostprocessStats DenseController::last_postprocess() const {
  std::lock_guard lock(mutex_);
  return last_finish_.postprocess;
}

void DenseController::reset() {
  std::lock_guard finish_lock(finish_mutex_);
  DenseSettings c;
  {
    std::lock_guard lock(mutex_);
    c = config_;
  }
  // A fresh stage also picks up the settings SIGHUP changed since the start; the old one is
  // destroyed (its background pairs cancelled) outside the lock.
  auto fresh = std::make_shared<qdslam::DenseStage>(c, camera_, registry_);
  std::shared_ptr<qdslam::DenseStage> old;
  {
    std::lock_guard lock(mutex_);
    old = std::move(stage_);
    stage_ = std::move(fresh);
    final_.reset();
    last_finish_ = {};
  }
}

void DenseController::set_matcher(const std::string& name) {
  std::lock_guard lock(mutex_);
  // Another plugin's parameters do not carry over.
  const PluginParams params = name == config_.densify.matcher ? config_.densify.matcher_params : PluginParams{};
  stage_->set_matcher(name, params);  // throws ConfigError for an unknown plugin; the old one stays
  config_.densify.matcher = name;
  config_.densify.matcher_params = params;
}

void DenseController::set_denoiser(const std::string& name) {
  std::lock_guard lock(mutex_);
  const PluginParams params =
      name == config_.postprocess.denoiser ? config_.postprocess.denoiser_params : PluginParams{};
  // The post-processor keeps the old stage on error; a running post-processing is not disturbed.
  stage_->set_denoiser(name, params);
  config_.postprocess.denoiser = name;
  config_.postprocess.denoiser_params = params;
}

std::string DenseController::reload(const DenseSettings& fresh) {
  std::lock_guard lock(mutex_);
  std::string msg;
  const auto add = [&msg](const std::string& part) { msg += (msg.empty() ? "" : ", ") + part; };
  // Plugins first: a bad name or parameter throws here, before anything has changed.
  const PostprocessConfig& np = fresh.postprocess;
  const PostprocessConfig& op = config_.postprocess;
  if (fresh.densify.matcher != config_.densify.matcher ||
      fresh.densify.matcher_params != config_.densify.matcher_params) {
    stage_->set_matcher(fresh.densify.matcher, fresh.densify.matcher_params);
    add("matcher '" + fresh.densify.matcher + "' for new pairs");
  }
  if (np.outlier_filter != op.outlier_filter || np.outlier_filter_params != op.outlier_filter_params) {
    stage_->set_outlier_filter(np.outlier_filter, np.outlier_filter_params);
    add("outlier filter '" + np.outlier_filter + "'");
  }
  if (np.denoiser != op.denoiser || np.denoiser_params != op.denoiser_params) {
    stage_->set_denoiser(np.denoiser, np.denoiser_params);
    add("denoiser '" + np.denoiser + "'");
  }
  // Everything else (window, Table I constants, kappa / rho / eta, tiles) takes effect with the
  // next reset, when a fresh stage is built from the reloaded config.
  DenseSettings rest_new = fresh, rest_old = config_;
  for (DenseSettings* c : {&rest_new, &rest_old}) {
    c->densify.matcher = rest_old.densify.matcher;
    c->densify.matcher_params = rest_old.densify.matcher_params;
    c->densify.enabled = true;
    c->postprocess.outlier_filter = op.outlier_filter;
    c->postprocess.outlier_filter_params = op.outlier_filter_params;
    c->postprocess.denoiser = op.denoiser;
    c->postprocess.denoiser_params = op.denoiser_params;
  }
  if (!same_yaml(rest_new.densify, rest_old.densify) || !same_yaml(rest_new.postprocess, rest_old.postprocess))
    add("other densify / post-processing settings at the next reset");
  config_.densify = fresh.densify;
  config_.densify.enabled = true;
  config_.postprocess = fresh.postprocess;
  return msg.empty() ? "densification unchanged" : msg;
}

std::string DenseController::matcher() const {
  std::lock_guard lock(mutex_);
  return config_.densify.matcher;
}

std::string DenseController::denoiser() const {
  std::lock_guard lock(mutex_);
  return config_.postprocess.denoiser;
}

}  // namespace qdslam::server
