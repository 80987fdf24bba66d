// Progress lines of the command-line tools on stderr: on a terminal one line redrawn in place
// (carriage return), in a log file or a pipe a whole line every `every` steps, so that a log
// never holds one endless line. Header-only; the tools share it.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <iostream>
#include <string>

namespace qdslam::tools {

class Progress {
 public:
  // `every`: off a terminal, print every every-th step (0 = never).
  explicit Progress(std::size_t every, bool enabled = true)
      : tty_(enabled && isatty(STDERR_FILENO) != 0), enabled_(enabled), every_(every) {}
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;
  ~Progress() { done(); }

  // Step `step` (counted from 1) with its text.
  void update(std::size_t step, const std::string& text) {
    if (!enabled_) return;
    if (tty_) {
      // Trailing blanks wipe what a longer previous line left.
      std::cerr << "\r" << text << "    " << std::flush;
      drawn_ = true;
    } else if (every_ > 0 && step % every_ == 0) {
      std::cerr << text << "\n";
    }
  }

  // Ends the redrawn line (a no-op off a terminal or when nothing was drawn).
  void done() {
    if (drawn_) std::cerr << "\n";
    drawn_ = false;
  }

 private:
  bool tty_, enabled_;
  std::size_t every_;
  bool drawn_ = false;
};

}  // namespace qdslam::tools
