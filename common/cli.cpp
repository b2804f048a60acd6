#include "common/cli.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>

#include "common/error.h"

namespace fwvr {

ArgParser::ArgParser(int argc, const char* const* argv, std::vector<std::string> switches)
    : switches_(std::move(switches)) {
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0 || arg.size() == 2) {
      positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2), value;
    const auto eq = name.find('=');
    const bool is_switch = std::find(switches_.begin(), switches_.end(), name) != switches_.end();
    if (eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    } else if (!is_switch) {
      require(i + 1 < argc, "option --" + name + " needs a value");
      value = argv[++i];
    }
    values_.emplace(name, value);
    used_.emplace(name, false);
  }
}

bool ArgParser::has(const std::string& name) const {
  const bool present = values_.count(name) > 0;
  if (present) used_[name] = true;
  return present;
}

std::optional<std::string> ArgParser::text(const std::string& name) const {
  const auto range = values_.equal_range(name);
  if (range.first == range.second) return std::nullopt;
  used_[name] = true;
  auto last = range.second;
  --last;
  return last->second;
}

std::string ArgParser::text(const std::string& name, const std::string& fallback) const {
  return text(name).value_or(fallback);
}

std::vector<std::string> ArgParser::all(const std::string& name) const {
  std::vector<std::string> out;
  const auto range = values_.equal_range(name);
  for (auto it = range.first; it != range.second; ++it) out.push_back(it->second);
  if (!out.empty()) used_[name] = true;
  return out;
}

int ArgParser::integer(const std::string& name, int fallback, int min, int max) const {
  const auto t = text(name);
  if (!t) return fallback;
  const int v = parse_int(*t, "--" + name);
  require(v >= min && v <= max, "--" + name + " must be in [" + std::to_string(min) + ", " +
                                    std::to_string(max) + "], got " + *t);
  return v;
}

double ArgParser::number(const std::string& name, double fallback, double min, double max) const {
  const auto t = text(name);
  if (!t) return fallback;
  const double v = parse_double(*t, "--" + name);
  require(v >= min && v <= max, "--" + name + " must be in [" + std::to_string(min) + ", " +
                                    std::to_string(max) + "], got " + *t);
  return v;
}

void ArgParser::reject_unknown(size_t positionals) const {
  for (const auto& [name, used] : used_)
    require(used, "unknown option --" + name + " (see --help)");
  require(positional_.size() <= positionals,
          "unexpected argument '" + (positional_.size() > positionals ? positional_[positionals] : "") +
              "' (see --help)");
}

int run_program(const char* program, int (*body)(int, char**), int argc, char** argv) {
  try {
    return body(argc, argv);
  } catch (const Error& e) {
    std::fprintf(stderr, "%s: %s\n", program, e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: internal error: %s\n", program, e.what());
    return 1;
  }
}

std::string join_names(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

int parse_int(const std::string& text, const std::string& what) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text.c_str(), &end, 10);
  require(!text.empty() && *end == '\0' && errno == 0 && v >= std::numeric_limits<int>::min() &&
              v <= std::numeric_limits<int>::max(),
          what + ": expected an integer, got '" + text + "'");
  return static_cast<int>(v);
}

double parse_double(const std::string& text, const std::string& what) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  require(!text.empty() && *end == '\0' && std::isfinite(v),
          what + ": expected a finite number, got '" + text + "'");
  return v;
}

}  // namespace fwvr
