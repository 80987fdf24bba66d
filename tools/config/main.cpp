// qdslam-config: prints the effective configuration (defaults, or a file merged over them)
// and checks config files, so a researcher sees every parameter, its default and range.
#include <CLI/CLI.hpp>
#include <iostream>

#include "core/base/error.hpp"
#include "core/pipeline/system_config.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Print or check a qdslam configuration (YAML). Without a file, prints the defaults (paper's Table I)."};
  std::string file;
  bool check_only = false;
  app.add_option("file", file, "config file to load over the defaults");
  app.add_flag("--check", check_only, "only validate the file; exit 0 if valid, 1 with the reason if not");
  CLI11_PARSE(app, argc, argv);
  try {
    const qdslam::SystemConfig cfg = file.empty() ? qdslam::SystemConfig{} : qdslam::load_system_config(file);
    if (check_only) {
      std::cout << (file.empty() ? std::string("defaults") : file) << ": valid\n";
    } else {
      std::cout << qdslam::print_system_config(cfg);
    }
  } catch (const qdslam::Error& e) {
    std::cerr << "qdslam-config: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
