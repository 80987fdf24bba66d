// Typed errors thrown at module, plugin and I/O boundaries (DESIGN.md rule 6).
// Library code never terminates the process; programs catch these and turn them into exit codes.
#pragma once

#include <stdexcept>
#include <string>

namespace qdslam {

// Base of every error qdslam throws on purpose.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A configuration value or key is invalid; the message names the key, the value and what is allowed.
class ConfigError : public Error {
 public:
  using Error::Error;
};

// A file is missing, unreadable or malformed; the message names the file.
class IoError : public Error {
 public:
  using Error::Error;
};

// Input data (an image, a pose, a point set) cannot be processed; the message says why.
class InputError : public Error {
 public:
  using Error::Error;
};

}  // namespace qdslam
