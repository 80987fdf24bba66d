// Command parsing and dispatch: each command reaches its ServerControl call with its argument,
// malformed commands get an error reply without reaching it, failures become error replies, and
// request / client ids come back.
#include "server/commands.hpp"

#include <gtest/gtest.h>

#include <stdexcept>

#include "core/base/error.hpp"

namespace qdslam::server {
namespace {

// Records the calls; `fail` makes the next call throw.
class Recorder final : public ServerControl {
 public:
  std::vector<std::string> calls;
  std::string fail;  // "error" -> qdslam::Error, "std" -> std::runtime_error, "int" -> a non-std exception

  std::string reset() override { return record("reset"); }
  std::string finish_exploration() override { return record("finish_exploration"); }
  std::string start_densification() override { return record("start_densification"); }
  std::string stop_densification() override { return record("stop_densification"); }
  std::string save_map(const std::string& p) override { return record("save_map:" + p); }
  std::string save_cloud(const std::string& p) override { return record("save_cloud:" + p); }
  std::string set_matcher(const std::string& n) override { return record("set_matcher:" + n); }
  std::string set_denoiser(const std::string& n) override { return record("set_denoiser:" + n); }
  std::string effective_config() const override { return "source:\n  kind: dataset\n"; }

 private:
  std::string record(const std::string& c) {
    calls.push_back(c);
    if (fail == "error") throw IoError("disk full writing '/x'");
    if (fail == "std") throw std::runtime_error("boom");
    if (fail == "int") throw 42;
    return "done " + c;
  }
};

transport::CommandReply send(Recorder& r, const std::string& cmd, const std::string& arg = "") {
  transport::Command c;
  c.request_id = 77;
  c.client_id = "nav-1";
  c.command = cmd;
  c.argument = arg;
  return dispatch_command(r, c);
}

TEST(ServerCommands, EveryCommandIsDispatchedWithItsArgument) {
  Recorder r;
  const std::vector<std::pair<std::string, std::string>> cases{
      {"reset", ""},           {"finish_exploration", ""}, {"start_densification", ""},  {"stop_densification", ""},
      {"save_map", "m.qdmap"}, {"save_cloud", "c.ply"},    {"set_matcher", "zncc_grad"}, {"set_denoiser", "none"}};
  for (const auto& [cmd, arg] : cases) {
    const auto reply = send(r, cmd, arg);
    EXPECT_TRUE(reply.ok) << cmd << ": " << reply.message;
    EXPECT_EQ(reply.request_id, 77u);
    EXPECT_EQ(reply.client_id, "nav-1");
    EXPECT_EQ(r.calls.back(), arg.empty() ? cmd : cmd + ":" + arg);
  }
  EXPECT_EQ(r.calls.size(), cases.size());
  // Every listed command is one the transport accepts as well.
  for (const auto& spec : command_specs()) {
    const auto& known = transport::known_commands();
    EXPECT_NE(std::find(known.begin(), known.end(), spec.name), known.end()) << spec.name;
  }
}

TEST(ServerCommands, GetConfigPutsTheYamlInThePayload) {
  Recorder r;
  const auto reply = send(r, "get_config");
  EXPECT_TRUE(reply.ok);
  EXPECT_EQ(reply.payload, "source:\n  kind: dataset\n");
  EXPECT_TRUE(r.calls.empty());
}

TEST(ServerCommands, ArgumentInTheCommandStringAndBlanksAreAccepted) {
  Recorder r;
  EXPECT_TRUE(send(r, "save_map /tmp/a b.qdmap").ok);
  EXPECT_EQ(r.calls.back(), "save_map:/tmp/a b.qdmap");
  EXPECT_TRUE(send(r, "  reset \n").ok);
  EXPECT_EQ(r.calls.back(), "reset");
  EXPECT_TRUE(send(r, "set_matcher", "  ncc ").ok);
  EXPECT_EQ(r.calls.back(), "set_matcher:ncc");
}

TEST(ServerCommands, MalformedCommandsAreErrorRepliesThatNeverReachTheServer) {
  Recorder r;
  auto expect_error = [&](const std::string& cmd, const std::string& arg, const std::string& part) {
    const auto reply = send(r, cmd, arg);
    EXPECT_FALSE(reply.ok) << cmd;
    EXPECT_NE(reply.message.find(part), std::string::npos) << reply.message;
    EXPECT_EQ(reply.request_id, 77u);
  };
  expect_error("explode", "", "unknown command 'explode'");
  expect_error("explode", "", "finish_exploration");  // the reply lists what exists
  expect_error("", "", "empty command");
  expect_error("save_map", "", "needs an argument: path");
  expect_error("set_denoiser", "  ", "plugin name");
  expect_error("reset", "now", "takes no argument");
  expect_error("RESET", "", "unknown");
  expect_error(std::string("reset\0x", 7), "", "unknown");
  EXPECT_TRUE(r.calls.empty());
}

TEST(ServerCommands, FailuresBecomeErrorRepliesNotCrashes) {
  Recorder r;
  r.fail = "error";
  auto reply = send(r, "save_cloud", "c.ply");
  EXPECT_FALSE(reply.ok);
  EXPECT_NE(reply.message.find("disk full writing '/x'"), std::string::npos);
  EXPECT_NE(reply.message.find("save_cloud failed"), std::string::npos);
  r.fail = "std";
  reply = send(r, "reset");
  EXPECT_FALSE(reply.ok);
  EXPECT_NE(reply.message.find("boom"), std::string::npos);
  r.fail = "int";
  reply = send(r, "finish_exploration");
  EXPECT_FALSE(reply.ok);
  EXPECT_NE(reply.message.find("unknown error"), std::string::npos);
}

}  // namespace
}  // namespace qdslam::server
