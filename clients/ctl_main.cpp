// qdslam-ctl: sends one command to a qdslam server and prints its reply.
//   qdslam-ctl finish_exploration
//   qdslam-ctl save_cloud /data/case42/dense.ply
// Exit codes: 0 the server replied ok, 1 the server replied with an error (or bad usage),
// 2 no reply within --timeout (no server, or it did not answer).
#include <iostream>

#include "clients/dds_cli.hpp"
#include "clients/nav_client.hpp"
#include "core/base/error.hpp"

using namespace qdslam;

int main(int argc, char** argv) {
  std::string known;
  for (const auto& c : transport::known_commands()) known += (known.empty() ? "" : ", ") + c;
  CLI::App app{"qdslam-ctl: send a command to a qdslam server and print the reply.\nCommands: " + known};
  client::DdsCli dds;
  dds.add_to(app);
  std::string command, argument;
  double timeout_s = 10;
  app.add_option("command", command, "command to send")->required()->check(CLI::IsMember(transport::known_commands()));
  app.add_option("argument", argument, "its argument (a path, a plugin name, ...)");
  app.add_option("--timeout", timeout_s, "seconds to wait for the server and its reply")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);

  try {
    client::NavClient nav(dds.options, "qdslam-ctl");
    const auto r = nav.command(command, argument, std::chrono::milliseconds(static_cast<long long>(timeout_s * 1000)));
    switch (r.outcome) {
      case client::CommandOutcome::kOk:
        std::cout << r.reply.message << "\n";
        if (!r.reply.payload.empty()) std::cout << r.reply.payload << (r.reply.payload.back() == '\n' ? "" : "\n");
        return 0;
      case client::CommandOutcome::kError:
        std::cerr << "qdslam-ctl: " << command << ": " << r.reply.message << "\n";
        return 1;
      case client::CommandOutcome::kTimeout:
        std::cerr << "qdslam-ctl: no reply to '" << command << "' within " << timeout_s << " s (domain "
                  << dds.options.domain_id << ", namespace '" << dds.options.topic_namespace << "')\n";
        return 2;
    }
    return 2;
  } catch (const Error& e) {
    std::cerr << "qdslam-ctl: " << e.what() << "\n";
    return 1;
  }
}
