// Internal helpers shared by the io readers and writers (whole-file reads and writes, line
// splitting, locale-free number parsing, directory listings). Not part of the public io API.
#pragma once

#include <cstddef>
#include <cstdio>
#include <filesystem>
#include <initializer_list>
#include <string>
#include <string_view>
#include <vector>

namespace qdslam::io_detail {

// Whole file as bytes. Throws IoError naming the file when it is missing or unreadable.
std::string read_file(const std::string& path);

// Writes the parts one after another into a new file (truncating). Throws IoError naming the
// file on any failure (including a failed close, e.g. a full disk).
void write_file(const std::string& path, std::initializer_list<std::string_view> parts);

// A read-only memory map of a whole file, for large binary bodies: no copy and no zero-filled
// buffer (page faults dominate the cost of big reads). Throws IoError naming the file.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  std::string_view view() const { return {data_, size_}; }

 private:
  const char* data_ = nullptr;
  std::size_t size_ = 0;
};

// A file written piecewise (so big bodies can be streamed in blocks through one small buffer).
// close() reports a failed flush; the destructor closes silently (after an exception).
class OutputFile {
 public:
  explicit OutputFile(std::string path);
  ~OutputFile();
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;
  void write(std::string_view bytes);
  void close();

 private:
  std::string path_;
  std::FILE* file_ = nullptr;
};

// Locale-independent number parsing of a whole token (a leading '+' is accepted).
bool parse_double(std::string_view token, double& out);
// Parses straight to float so that a float's shortest decimal form round-trips bit-exactly.
bool parse_float(std::string_view token, float& out);
bool parse_int64(std::string_view token, long long& out);

// Splits at spaces, tabs and '\r'; empty tokens are dropped.
std::vector<std::string_view> split_ws(std::string_view line);
// Same, into an existing vector (cleared first) to avoid reallocations in hot loops.
void split_ws(std::string_view line, std::vector<std::string_view>& out);

// Iterates over the lines of a text buffer, counting them from 1. The '\n' is not part of the
// line; a trailing '\r' is removed.
class LineReader {
 public:
  explicit LineReader(std::string_view text, std::size_t start = 0) : text_(text), pos_(start) {}
  bool next(std::string_view& line);
  std::size_t line_number() const { return line_number_; }
  std::size_t position() const { return pos_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t line_number_ = 0;
};

// Lower-case copy (ASCII only).
std::string to_lower(std::string_view s);

// Files in `dir` (not recursive) whose lower-cased extension is one of `extensions` (with dot,
// e.g. ".png"), sorted by file name. Empty when `dir` is not a directory.
std::vector<std::filesystem::path> list_files(const std::filesystem::path& dir,
                                              const std::vector<std::string>& extensions);

// True for a regular file.
bool is_file(const std::filesystem::path& p);
bool is_dir(const std::filesystem::path& p);

}  // namespace qdslam::io_detail
