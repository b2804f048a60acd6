#pragma once
// Command lines of the fwvr programs: a thin layer over CLI11 (libcli11-dev).
// Every program builds a CLI::App, binds its options straight to the fields
// of its options struct (so --help shows the real defaults), and calls
// parse_command_line(). What this adds to CLI11:
//   * the same -h/--help, --version (the CMake project version) and error
//     text everywhere: "<program>: <CLI11's message>" and "Run with --help";
//   * exit codes: --help and --version exit 0, any parse error exits 2 (the
//     code docs/operations.md gives for bad input);
//   * validators for the values CLI11 does not know: finite numbers, and
//     checked_by(parse) for anything a fwvr parse function accepts (kernel
//     names, X,Y,Z vectors, NAME=VALUE) with that function's message;
//   * a config-file reader (ConfigFile) that keeps repeated keys that are not
//     adjacent (CLI11 merges only adjacent repeats and drops later ones).
// Parsing itself is CLI11's.

#include <CLI/CLI.hpp>

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "common/geometry.h"

namespace fwvr {

struct TlsClientOptions;  // common/tls.h

// The project version from CMake's project(VERSION ...), e.g. "0.1.0".
const char* version();

// Sets up `app` as every fwvr program's: -h/--help, --version printing
// "<name> <version>", defaults shown in --help, help columns wide enough for
// the option names, the failure message above.
void setup_app(CLI::App& app);

// Parses argv into the options bound to `app`. Returns std::nullopt when the
// program should go on, or the exit code when it must stop now (0 after
// --help/--version, which CLI11 printed on stdout; 2 after a parse error,
// printed on stderr).
std::optional<int> parse_command_line(CLI::App& app, int argc, char** argv);

// Reads the config file as CLI11's TOML/INI reader does ("key = value",
// "[section]", '#' and ';' comments, quoted strings, [a, b] arrays), then
// gathers repeated keys of one section into one item, in file order, so
//   volume = a=/x
//   phantom = p=64
//   volume = b=/y
// gives --volume both values. (CLI11 itself takes only the first run of a key.)
class ConfigFile : public CLI::ConfigTOML {
 public:
  std::vector<CLI::ConfigItem> from_config(std::istream& input) const override;
};

// Number validator: the text converts to a finite double (CLI::Range alone
// lets NaN through, since every comparison with NaN is false).
extern const CLI::Validator kFinite;

// A validator that runs `parse(text)` and reports the fwvr::Error it throws as
// the option's error (CLI11 prefixes the option name). `description` is shown
// in --help in place of the type name (e.g. "X,Y,Z").
CLI::Validator checked_by(std::function<void(const std::string&)> parse, std::string description);

// "--name X,Y,Z" into `target` (parse_vec3: three finite numbers; whether
// zero is allowed is the caller's business); --help shows the current value
// as its default.
CLI::Option* add_vec3_option(CLI::App& app, const std::string& name, Vec3& target, const std::string& help);

// A client's --tls, --tls-ca FILE and --tls-name NAME in `group` (fwvr-client
// and fwvr-viewer); --tls-ca or --tls-name imply --tls.
void add_tls_client_options(CLI::App& app, TlsClientOptions& tls, const std::string& group);

// The error edge of every fwvr program: runs body(argc, argv) and returns its
// exit code; fwvr::Error (bad input) prints "<program>: message" and gives 2,
// any other exception "<program>: internal error: ..." and 1. Applies
// configure_allocator (common/allocator.h) first.
int run_program(const char* program, int (*body)(int, char**), int argc, char** argv);

// "a, b, c" (for --help texts listing kernel, wavelet and storage names).
std::string join_names(const std::vector<std::string>& names);

// "x,y,z" with %g (for a Vec3 default in --help).
std::string vec3_text(const Vec3& v);

}  // namespace fwvr
