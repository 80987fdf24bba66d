// Typed plugin parameters (plugin_params.hpp).
#include "core/dense/plugin_params.hpp"

#include <cctype>
#include <charconv>
#include <cmath>
#include <sstream>

#include "core/base/error.hpp"

namespace qdslam {
namespace {

std::string trimmed(const std::string& s) {
  std::size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

std::string lowered(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

template <class T>
std::string range_text(T lo, T hi) {
  std::ostringstream os;
  os.precision(10);
  os << "[" << lo << ", " << hi << "]";
  return os.str();
}

[[noreturn]] void bad_value(const std::string& key, const std::string& value, const std::string& what) {
  throw ConfigError("plugin parameter '" + key + "': value '" + value + "' " + what);
}

template <class T>
T parse_number(const std::string& key, const std::string& text, T lo, T hi, const char* type) {
  const std::string t = trimmed(text);
  T v{};
  const char* first = t.data();
  const char* last = t.data() + t.size();
  // from_chars does not take a leading '+', which YAML users write.
  if (first != last && *first == '+') ++first;
  const auto [ptr, ec] = std::from_chars(first, last, v);
  if (t.empty() || ec != std::errc() || ptr != last) {
    bad_value(key, text, std::string("is not ") + type + " (allowed " + range_text(lo, hi) + ")");
  }
  if (!(v >= lo && v <= hi)) bad_value(key, text, "is out of the allowed range " + range_text(lo, hi));
  return v;
}

}  // namespace

double param_double(const PluginParams& params, const std::string& key, double def, double lo, double hi) {
  const auto it = params.find(key);
  if (it == params.end()) return def;
  return parse_number<double>(key, it->second, lo, hi, "a number");
}

int param_int(const PluginParams& params, const std::string& key, int def, int lo, int hi) {
  const auto it = params.find(key);
  if (it == params.end()) return def;
  return parse_number<int>(key, it->second, lo, hi, "an integer");
}

bool param_bool(const PluginParams& params, const std::string& key, bool def) {
  const auto it = params.find(key);
  if (it == params.end()) return def;
  const std::string v = lowered(trimmed(it->second));
  if (v == "true" || v == "yes" || v == "on" || v == "1") return true;
  if (v == "false" || v == "no" || v == "off" || v == "0") return false;
  bad_value(key, it->second, "is not a boolean (allowed true/false)");
}

std::string param_choice(const PluginParams& params, const std::string& key, const std::string& def,
                         const std::vector<std::string>& allowed) {
  const auto it = params.find(key);
  if (it == params.end()) return def;
  const std::string v = trimmed(it->second);
  std::string list;
  for (const auto& a : allowed) {
    if (a == v) return v;
    list += (list.empty() ? "" : ", ") + a;
  }
  bad_value(key, it->second, "is not allowed (one of {" + list + "})");
}

void check_param_keys(const std::string& plugin, const PluginParams& params,
                      const std::vector<PluginParameter>& accepted) {
  for (const auto& [key, value] : params) {
    bool known = false;
    for (const auto& p : accepted) known = known || p.name == key;
    if (known) continue;
    std::string list;
    for (const auto& p : accepted) list += (list.empty() ? "" : ", ") + p.name;
    throw ConfigError("plugin '" + plugin + "': unknown parameter '" + key + "' (accepted: " +
                      (list.empty() ? std::string("none") : list) + ")");
  }
}

}  // namespace qdslam
