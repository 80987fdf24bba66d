// Reflection-style configuration: each module's config struct lists its fields once in a
// visit() member, and the generic visitors here parse YAML into it (unknown keys and
// out-of-range values are errors naming key, value and allowed range), validate it and print it.
//
//   struct FooConfig {
//     double tau = 0.3;  // in-class default
//     template <class V> void visit(V& v) { v("tau", tau, "NCC threshold", qdslam::in_range(-1.0, 1.0)); }
//     void check() const {}  // optional cross-field checks, throw ConfigError
//   };
//
// Sections nest: a visit() may call v.section("name", member) for a sub-struct.
// A StringMap field (e.g. per-plugin parameters) is a free-form mapping of scalars: the reader
// takes any keys (their owner checks them later), the writer prints a map ({} when empty).
#pragma once

#include <yaml-cpp/yaml.h>

#include <charconv>
#include <concepts>
#include <initializer_list>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "core/base/error.hpp"

namespace qdslam {

// Inclusive numeric range constraint.
template <class T>
struct Range {
  T lo;
  T hi;
};
template <class T>
Range<T> in_range(T lo, T hi) {
  return {lo, hi};
}
template <class T>
Range<T> at_least(T lo) {
  return {lo, std::numeric_limits<T>::max()};
}

// Free-form key -> value text field (YAML mapping of scalars).
using StringMap = std::map<std::string, std::string>;

// Allowed values of a string field.
struct OneOf {
  std::vector<std::string> values;
  OneOf(std::initializer_list<std::string> v) : values(v) {}
};

// No constraint (any value of the field's type).
struct Unconstrained {};

namespace config_detail {

template <class T>
std::string describe(const Range<T>& r) {
  std::ostringstream os;
  os << "[" << r.lo << ", ";
  if (r.hi == std::numeric_limits<T>::max()) {
    os << "inf)";
  } else {
    os << r.hi << "]";
  }
  return os.str();
}
inline std::string describe(const OneOf& o) {
  std::string s = "one of {";
  for (size_t i = 0; i < o.values.size(); ++i) s += (i ? ", " : "") + o.values[i];
  return s + "}";
}
inline std::string describe(const Unconstrained&) { return "any"; }

template <class T>
bool satisfies(const T& v, const Range<T>& r) {
  return v >= r.lo && v <= r.hi;  // false for NaN as well
}
inline bool satisfies(const std::string& v, const OneOf& o) {
  for (const auto& a : o.values)
    if (a == v) return true;
  return false;
}
template <class T>
bool satisfies(const T&, const Unconstrained&) {
  return true;
}

template <class T>
std::string show(const T& v) {
  if constexpr (std::same_as<T, bool>) {
    return v ? "true" : "false";
  } else if constexpr (std::same_as<T, std::string>) {
    return "'" + v + "'";
  } else {
    std::ostringstream os;
    os.precision(10);
    os << v;
    return os.str();
  }
}

inline std::string join(std::string_view a, std::string_view b) {
  return a.empty() ? std::string(b) : std::string(a) + "." + std::string(b);
}

template <class T, class C>
void check_value(const std::string& key, const T& v, const C& c) {
  if (!satisfies(v, c)) {
    throw ConfigError("config key '" + key + "': value " + show(v) + " is out of the allowed range " +
                      describe(c));
  }
}

}  // namespace config_detail

// Checks every field of an already filled struct (defaults or values set in code).
class ConfigValidator {
 public:
  explicit ConfigValidator(std::string prefix = {}) : prefix_(std::move(prefix)) {}
  template <class T, class C = Unconstrained>
  void operator()(std::string_view name, T& value, std::string_view /*doc*/, const C& c = {}) {
    config_detail::check_value(config_detail::join(prefix_, name), value, c);
  }
  // Free-form maps are checked by whoever consumes them (e.g. the plugin registry).
  void operator()(std::string_view /*name*/, StringMap& /*value*/, std::string_view /*doc*/) {}
  template <class S>
  void section(std::string_view name, S& sub) {
    ConfigValidator v(config_detail::join(prefix_, name));
    sub.visit(v);
    if constexpr (requires { sub.check(); }) sub.check();
  }

 private:
  std::string prefix_;
};

// Reads a YAML mapping into a config struct; every key of the mapping must be a field.
class YamlConfigReader {
 public:
  YamlConfigReader(const YAML::Node& node, std::string prefix, std::string source)
      : node_(node), prefix_(std::move(prefix)), source_(std::move(source)) {
    if (node_ && !node_.IsNull() && !node_.IsMap()) {
      throw ConfigError(where() + "section '" + (prefix_.empty() ? "<top>" : prefix_) +
                        "' must be a mapping of key: value");
    }
  }

  template <class T, class C = Unconstrained>
  void operator()(std::string_view name, T& value, std::string_view /*doc*/, const C& c = {}) {
    const std::string key = config_detail::join(prefix_, name);
    known_.insert(std::string(name));
    if (node_ && node_.IsMap()) {
      if (const YAML::Node v = node_[std::string(name)]) {
        if (!v.IsScalar()) throw ConfigError(where() + "config key '" + key + "' must be a scalar value");
        try {
          value = v.as<T>();
        } catch (const YAML::Exception&) {
          throw ConfigError(where() + "config key '" + key + "': value '" + v.Scalar() + "' is not a valid " +
                            type_name<T>() + " (allowed: " + config_detail::describe(c) + ")");
        }
      }
    }
    try {
      config_detail::check_value(key, value, c);
    } catch (const ConfigError& e) {
      throw ConfigError(where() + e.what());
    }
  }

  // A mapping of scalars replaces the whole map (so a file can also clear it with {}); null = {}.
  void operator()(std::string_view name, StringMap& value, std::string_view /*doc*/) {
    const std::string key = config_detail::join(prefix_, name);
    known_.insert(std::string(name));
    if (!node_ || !node_.IsMap()) return;
    const YAML::Node v = node_[std::string(name)];
    if (!v) return;
    if (v.IsNull()) {
      value.clear();
      return;
    }
    if (!v.IsMap()) throw ConfigError(where() + "config key '" + key + "' must be a mapping of key: value");
    StringMap read;
    for (const auto& kv : v) {
      if (!kv.first.IsScalar()) throw ConfigError(where() + "config key '" + key + "' has a non-scalar key");
      const std::string sub = kv.first.Scalar();
      if (!kv.second.IsScalar()) {
        throw ConfigError(where() + "config key '" + config_detail::join(key, sub) + "' must be a scalar value");
      }
      read[sub] = kv.second.Scalar();
    }
    value = std::move(read);
  }

  template <class S>
  void section(std::string_view name, S& sub) {
    known_.insert(std::string(name));
    YAML::Node child;
    if (node_ && node_.IsMap()) child = node_[std::string(name)];
    YamlConfigReader r(child, config_detail::join(prefix_, name), source_);
    sub.visit(r);
    r.reject_unknown();
    if constexpr (requires { sub.check(); }) {
      try {
        sub.check();
      } catch (const ConfigError& e) {
        throw ConfigError(where() + e.what());
      }
    }
  }

  // Throws for the first key in the mapping that no field consumed.
  void reject_unknown() const {
    if (!node_ || !node_.IsMap()) return;
    for (const auto& kv : node_) {
      const std::string k = kv.first.as<std::string>();
      if (!known_.count(k)) {
        std::string allowed;
        for (const auto& a : known_) allowed += (allowed.empty() ? "" : ", ") + a;
        throw ConfigError(where() + "unknown config key '" + config_detail::join(prefix_, k) +
                          "' (allowed here: " + allowed + ")");
      }
    }
  }

 private:
  template <class T>
  static const char* type_name() {
    if constexpr (std::same_as<T, bool>) return "boolean (true/false)";
    else if constexpr (std::integral<T>) return "integer";
    else if constexpr (std::floating_point<T>) return "number";
    else return "string";
  }
  std::string where() const { return source_.empty() ? std::string() : source_ + ": "; }

  YAML::Node node_;
  std::string prefix_;
  std::string source_;
  std::set<std::string> known_;
};

// Writes a config struct as commented YAML (the effective config printed at start-up).
class YamlConfigWriter {
 public:
  explicit YamlConfigWriter(YAML::Emitter& out) : out_(out) {}
  template <class T, class C = Unconstrained>
  void operator()(std::string_view name, T& value, std::string_view doc, const C& c = {}) {
    out_ << YAML::Key << std::string(name) << YAML::Value;
    if constexpr (std::floating_point<T>) {
      // Shortest text that reads back to the same double (0.05, not 0.050000000000000003).
      char buf[64];
      const auto res = std::to_chars(buf, buf + sizeof buf, value);
      out_ << std::string(buf, res.ptr);
    } else {
      out_ << value;
    }
    std::string allowed = config_detail::describe(c);
    if constexpr (std::same_as<T, bool>) allowed = "true/false";
    out_ << YAML::Comment(std::string(doc) + " — allowed " + allowed);
  }
  void operator()(std::string_view name, StringMap& value, std::string_view doc) {
    out_ << YAML::Key << std::string(name) << YAML::Value;
    if (value.empty()) {
      out_ << YAML::Flow << YAML::BeginMap << YAML::EndMap << YAML::Comment(std::string(doc));
      return;
    }
    // The comment goes on the key's line, not after the last entry where it would read as that entry's.
    out_ << YAML::Comment(std::string(doc)) << YAML::BeginMap;
    // Quoted so that a value such as "1e-3" or "yes" reads back as the same text.
    for (const auto& [k, v] : value) out_ << YAML::Key << k << YAML::Value << YAML::DoubleQuoted << v;
    out_ << YAML::EndMap;
  }
  template <class S>
  void section(std::string_view name, S& sub) {
    out_ << YAML::Key << std::string(name) << YAML::Value << YAML::BeginMap;
    sub.visit(*this);
    out_ << YAML::EndMap;
  }

 private:
  YAML::Emitter& out_;
};

// Parses the whole mapping `node` into a fresh T (defaults for absent keys).
template <class T>
T config_from_yaml(const YAML::Node& node, const std::string& source = {}) {
  T cfg;
  YamlConfigReader r(node, {}, source);
  cfg.visit(r);
  r.reject_unknown();
  if constexpr (requires { cfg.check(); }) {
    try {
      cfg.check();
    } catch (const ConfigError& e) {
      throw ConfigError((source.empty() ? std::string() : source + ": ") + e.what());
    }
  }
  return cfg;
}

// Loads a YAML file into T; a missing or unparsable file is a ConfigError naming it.
template <class T>
T load_config_file(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw ConfigError("cannot open config file '" + path + "'");
  } catch (const YAML::Exception& e) {
    throw ConfigError("config file '" + path + "' is not valid YAML: " + e.what());
  }
  return config_from_yaml<T>(root, path);
}

template <class T>
std::string config_to_yaml(const T& cfg) {
  T copy = cfg;
  YAML::Emitter out;
  out << YAML::BeginMap;
  YamlConfigWriter w(out);
  copy.visit(w);
  out << YAML::EndMap;
  return out.c_str();
}

template <class T>
void validate_config(const T& cfg) {
  T copy = cfg;
  ConfigValidator v;
  copy.visit(v);
  if constexpr (requires { copy.check(); }) copy.check();
}

}  // namespace qdslam
