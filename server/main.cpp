// qdslam-server: the SLAM daemon. Reads frames from a camera (V4L2, libcamera) or a recording,
// tracks, maps and densifies them, and publishes poses, maps, clouds and status over DDS (ROS 2
// wire types); takes commands on rt/<ns>/command. Logs to stderr (journald under systemd).
//
// Exit codes: 0 ok (finite source finished, or stopped by SIGTERM/SIGINT); 1 bad config or usage;
// 2 the source failed to start; 3 runtime failure (source lost for good, a stage failed, or a second
// SIGTERM/SIGINT while stopping); 4 the DDS participant failed to start.
#include <poll.h>

#include <CLI/CLI.hpp>
#include <array>
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <mutex>

#include "core/base/log.hpp"
#include "core/base/malloc_tuning.hpp"
#include "server/commands.hpp"
#include "server/daemon/sd_notify.hpp"
#include "server/daemon/signals.hpp"
#include "server/integrations/igtl_sink.hpp"
#include "server/integrations/viewer_sink.hpp"
#include "server/pipeline/server_commands.hpp"
#include "server/pipeline/server_pipeline.hpp"
#include "server/preflight.hpp"
#include "server/sources/libcamera_source.hpp"
#include "server/transport_sink.hpp"
#include "transport/hugepage_malloc.hpp"

using namespace qdslam;
using namespace qdslam::server;

namespace {

constexpr int kExitOk = 0, kExitConfig = 1, kExitSource = 2, kExitRuntime = 3, kExitTransport = 4;

struct CommandGate {
  std::mutex mutex;
  ServerPipeline* pipeline = nullptr;
};

struct Options {
  std::string config;
  bool print_config = false, check_config = false, keep_running = false;
};

int serve(const Options& opt, SignalFd& signals) {
  ServerConfig config;
  try {
    config = load_server_config(opt.config);
  } catch (const ConfigError& e) {
    std::cerr << "qdslam-server: " << e.what() << "\n";
    return kExitConfig;
  }
  if (opt.print_config) {
    std::cout << print_server_config(config);
    return kExitOk;
  }
  set_log_level(config.slam.log_level);
  log().info("qdslam-server: configuration {}", opt.config);
  log().debug("effective configuration:\n{}", print_server_config(config));

  PluginRegistry& registry = PluginRegistry::instance();
  try {
    check_config(config, registry);
  } catch (const Error& e) {
    std::cerr << "qdslam-server: " << opt.config << ": " << e.what() << "\n";
    return kExitConfig;
  }
  OpenedSource opened;
  try {
    opened = open_source(config);
  } catch (const ConfigError& e) {
    std::cerr << "qdslam-server: " << opt.config << ": " << e.what() << "\n";
    return kExitConfig;
  } catch (const Error& e) {
    std::cerr << "qdslam-server: source: " << e.what() << "\n";
    return kExitSource;
  }
  const SourceFormat f = opened.source->format();
  log().info("source: {} ({}x{}, calibration from {})", opened.source->description(), f.width, f.height,
             opened.calibration_origin);
  if (opt.check_config) {
    opened.source->close();
    std::cout << "configuration OK: " << opened.source->description() << ", " << f.width << "x" << f.height
              << ", calibration from " << opened.calibration_origin;
    if (config.slam.densify.enabled) {
      std::cout << ", plugins " << config.slam.densify.matcher << " / " << config.slam.postprocess.outlier_filter
                << " / " << config.slam.postprocess.denoiser;
    }
    std::cout << "\n";
    return kExitOk;
  }

  // Commands run on the publisher's command thread; the gate lets shutdown wait for one in
  // flight and turns later ones away, so no command touches a pipeline being destroyed. Declared
  // before the publisher so that it outlives the publisher's threads.
  CommandGate gate;
  std::unique_ptr<transport::SlamPublisher> publisher;
  try {
    publisher = std::make_unique<transport::SlamPublisher>(dds_options(config.transport));
  } catch (const std::exception& e) {
    std::cerr << "qdslam-server: DDS: " << e.what() << "\n";
    return kExitTransport;
  }
  TransportSink dds_sink(*publisher);
  // OpenIGTLink beside DDS when configured: each sink only posts, neither waits for a client.
  std::unique_ptr<IgtlServer> igtl;
  std::unique_ptr<IgtlSink> igtl_sink;
  if (config.integrations.openigtlink.enabled) {
    try {
      igtl = std::make_unique<IgtlServer>(config.integrations.openigtlink);
    } catch (const std::exception& e) {
      std::cerr << "qdslam-server: " << e.what() << "\n";
      return kExitTransport;
    }
    igtl_sink = std::make_unique<IgtlSink>(*igtl);
  }
  // The browser view likewise (integrations.viewer).
  std::unique_ptr<ViewerServer> viewer;
  std::unique_ptr<ViewerSink> viewer_sink;
  if (config.integrations.viewer.enabled) {
    try {
      viewer = std::make_unique<ViewerServer>(config.integrations.viewer, "live",
                                              "qdslam-server: " + opened.source->description());
    } catch (const std::exception& e) {
      std::cerr << "qdslam-server: " << e.what() << "\n";
      return kExitTransport;
    }
    viewer_sink = std::make_unique<ViewerSink>(*viewer);
  }
  std::vector<PublishSink*> sinks{&dds_sink};
  if (igtl_sink) sinks.push_back(igtl_sink.get());
  if (viewer_sink) sinks.push_back(viewer_sink.get());
  FanOutSink sink(sinks);
  std::unique_ptr<ServerPipeline> pipeline;
  try {
    pipeline = std::make_unique<ServerPipeline>(config, std::move(opened.source), opened.intrinsics, sink, &registry);
  } catch (const ConfigError& e) {
    std::cerr << "qdslam-server: " << opt.config << ": " << e.what() << "\n";
    return kExitConfig;
  }
  gate.pipeline = pipeline.get();
  const auto run_command = [&gate](const transport::Command& c) {
    std::lock_guard lock(gate.mutex);
    if (gate.pipeline) return dispatch_command(gate.pipeline->commands(), c);
    transport::CommandReply r;
    r.request_id = c.request_id;
    r.client_id = c.client_id;
    r.message = "the server is shutting down";
    return r;
  };
  publisher->on_command(run_command);
  if (viewer) {
    std::vector<viewer_wire::CommandInfo> buttons;
    for (const auto& spec : command_specs()) buttons.push_back({spec.name, spec.argument, spec.doc});
    viewer->set_commands(buttons, run_command);
  }
  if (const int n = config.transport.wait_for_subscribers; n > 0) {
    log().info("waiting up to {} ms for {} subscriber(s) before capture starts",
               config.transport.wait_for_subscribers_ms, n);
    if (!publisher->wait_for_subscribers(static_cast<std::size_t>(n),
                                         std::chrono::milliseconds(config.transport.wait_for_subscribers_ms))) {
      log().warn("only {} pose subscriber(s) after {} ms; starting anyway", publisher->pose_subscribers(),
                 config.transport.wait_for_subscribers_ms);
    }
  }
  pipeline->start();
  sd_notify("READY=1\nSTATUS=tracking");
  log().info("qdslam-server: running; topics rt/{}/..., domain {}", config.transport.topic_namespace,
             config.transport.domain_id);

  bool stopping = false, served_after_finish = false;
  for (;;) {
    std::array<pollfd, 2> fds{{{signals.fd(), POLLIN, 0}, {pipeline->done_fd(), POLLIN, 0}}};
    // Once finished with --keep-running, only signals end the process.
    const nfds_t n = served_after_finish ? 1 : 2;
    if (::poll(fds.data(), n, -1) < 0) {
      if (errno == EINTR) continue;
      log().error("poll: {}", std::strerror(errno));
      break;
    }
    bool done = false;
    while (auto sig = signals.take()) {
      if (*sig == SIGHUP) {
        try {
          log().info("SIGHUP: reloading {}: {}", opt.config,
                     pipeline->commands().reload(load_server_config(opt.config)));
        } catch (const std::exception& e) {
          log().error("SIGHUP: {} not reloaded, the running configuration stays: {}", opt.config, e.what());
        }
        continue;
      }
      if (stopping) {
        log().error("second {}: exiting at once", strsignal(*sig));
        std::_Exit(kExitRuntime);
      }
      log().info("{}: stopping (frames already captured are still tracked)", strsignal(*sig));
      sd_notify("STOPPING=1");
      stopping = true;
      pipeline->request_stop();
      if (served_after_finish) done = true;
    }
    if (!served_after_finish && (fds[1].revents & POLLIN)) {
      if (pipeline->outcome() == RunOutcome::kFinished && opt.keep_running && !stopping) {
        served_after_finish = true;
        sd_notify("STATUS=exploration finished, serving the clouds");
        log().info("exploration finished; --keep-running: serving the clouds until SIGTERM/SIGINT");
      } else {
        done = true;
      }
    }
    if (done) break;
  }
  const RunOutcome outcome = pipeline->wait();
  if (!stopping) sd_notify("STOPPING=1");
  for (const auto& w : pipeline->commands().save_on_exit()) log().info("{}", w);
  if (!pipeline->flush_publishing(std::chrono::seconds(5))) {
    log().warn("some subscribers did not acknowledge the last samples within 5 s");
  }
  {
    std::lock_guard lock(gate.mutex);
    gate.pipeline = nullptr;
  }
  log().info("qdslam-server: {} frames captured, {} dropped (tracking behind), {} tracked, {} poses published",
             pipeline->frames_captured(), pipeline->frames_dropped(), pipeline->frames_tracked(),
             pipeline->poses_published());
  if (outcome == RunOutcome::kFailed) {
    log().error("qdslam-server: {}", pipeline->failure());
    return kExitRuntime;
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  // Before anything else: clouds are packed into huge pages (transport/hugepage_malloc.hpp).
  qdslam::transport::reexec_with_hugepage_malloc(argv);
  qdslam::keep_freed_memory_for_reuse();  // per-frame buffers are reused (core/base/malloc_tuning.hpp)
  CLI::App app{
      "qdslam-server: real-time monocular quasi-dense SLAM daemon. Publishes poses, keyframes, the sparse map, the "
      "dense cloud and status over DDS (ROS 2 wire types) and takes commands on rt/<namespace>/command.\n"
      "Exit codes: 0 ok, 1 bad config/usage, 2 source failed to start, 3 runtime failure, 4 DDS failed to start.\n"
      "Signals: SIGTERM/SIGINT stop gracefully (a second one exits at once), SIGHUP reloads the safe settings."};
  Options opt;
  app.add_option("--config", opt.config, "server YAML config (see config/server.yaml)")->required();
  app.add_flag("--print-config", opt.print_config, "print the effective configuration (every key) and exit");
  app.add_flag("--check-config", opt.check_config,
               "check the config, its files and plugins, open the source once, and exit");
  app.add_flag("--keep-running", opt.keep_running,
               "with a finite source: after the exploration is finished keep serving the clouds until a signal");
  CLI11_PARSE(app, argc, argv);
  try {
    // Before any thread exists, so that every thread inherits the blocked signals.
    SignalFd signals;
    quiet_libcamera_logging();
    return serve(opt, signals);
  } catch (const ConfigError& e) {
    std::cerr << "qdslam-server: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    std::cerr << "qdslam-server: " << e.what() << "\n";
    return kExitRuntime;
  }
}
