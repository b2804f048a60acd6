#pragma once
// Command-line parsing shared by the fwvr programs. Options are "--name value"
// or "--name=value"; switches are "--name". Every value is checked here, at the
// edge: a malformed number, a value out of range or an unknown option raises
// fwvr::Error naming the option, and main() turns it into exit code 2.

#include <cstddef>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace fwvr {

class ArgParser {
 public:
  // `switches` are the options that take no value (e.g. "help", "stages").
  ArgParser(int argc, const char* const* argv, std::vector<std::string> switches);

  bool has(const std::string& name) const;
  std::optional<std::string> text(const std::string& name) const;
  std::string text(const std::string& name, const std::string& fallback) const;
  // All values of a repeatable option, in order.
  std::vector<std::string> all(const std::string& name) const;
  int integer(const std::string& name, int fallback, int min, int max) const;
  double number(const std::string& name, double fallback, double min, double max) const;

  // Throws fwvr::Error for any option that no accessor asked for (a typo),
  // and for a positional argument beyond the first `positionals` (the ones
  // the program takes; none for most).
  void reject_unknown(size_t positionals = 0) const;
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::multimap<std::string, std::string> values_;
  std::vector<std::string> positional_;
  std::vector<std::string> switches_;
  mutable std::map<std::string, bool> used_;
};

// The error edge of every fwvr program: runs body(argc, argv) and returns its
// exit code; fwvr::Error (bad input) prints "<program>: message" and gives 2,
// any other exception "<program>: internal error: ..." and 1.
int run_program(const char* program, int (*body)(int, char**), int argc, char** argv);

// "a, b, c" (for --help texts listing kernel, wavelet and storage names).
std::string join_names(const std::vector<std::string>& names);

// Strict conversions (whole string, finite), throwing fwvr::Error naming `what`.
int parse_int(const std::string& text, const std::string& what);
double parse_double(const std::string& text, const std::string& what);

}  // namespace fwvr
