#include "common/cli.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <iostream>
#include <map>
#include <sstream>

#include "common/allocator.h"
#include "common/error.h"
#include "common/tls.h"

#ifndef FWVR_VERSION
#error "FWVR_VERSION is set by common/CMakeLists.txt from project(VERSION ...)"
#endif

namespace fwvr {

const char* version() { return FWVR_VERSION; }

void setup_app(CLI::App& app) {
  app.set_version_flag("--version", app.get_name() + " " + version(), "Print the version and exit");
  app.set_help_flag("-h,--help", "Print this help and exit");
  app.option_defaults()->always_capture_default();
  app.get_formatter()->column_width(34);
  app.failure_message([](const CLI::App* a, const CLI::Error& e) {
    return a->get_name() + ": " + e.what() + "\nRun with --help for more information.\n";
  });
}

std::optional<int> parse_command_line(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // An unknown option is reported as such even when CLI11 first found a
    // missing --required or a --needs: a typo in a flag's name otherwise
    // shows up as "--output is required".
    // They are listed in command-line order (CLI11 2.1.2 itself prints
    // "--szie 3" as "3 --szie").
    std::vector<std::string> extras = app.remaining(), ordered;
    for (int i = 1; i < argc; ++i)
      if (const auto it = std::find(extras.begin(), extras.end(), argv[i]); it != extras.end()) {
        ordered.push_back(*it);
        extras.erase(it);
      }
    ordered.insert(ordered.end(), extras.begin(), extras.end());
    std::reverse(ordered.begin(), ordered.end());  // ExtrasError joins its list back to front (rjoin)
    const bool stop = e.get_exit_code() == 0;  // --help, --version
    const int code = !stop && !ordered.empty() ? app.exit(CLI::ExtrasError(ordered))
                                               : app.exit(e);  // help/version on stdout, errors on stderr
    return code == 0 ? 0 : 2;
  }
  return std::nullopt;
}

std::vector<CLI::ConfigItem> ConfigFile::from_config(std::istream& input) const {
  std::vector<CLI::ConfigItem> parsed = CLI::ConfigTOML::from_config(input);
  // Gather each key's inputs into its first occurrence. Section markers
  // ("++"/"--" names) are never merged: they delimit subcommand sections.
  std::vector<CLI::ConfigItem> out;
  std::map<std::string, size_t> first;
  for (auto& item : parsed) {
    const bool marker = item.name == "++" || item.name == "--";
    const std::string key = item.fullname();
    if (!marker) {
      if (const auto it = first.find(key); it != first.end()) {
        auto& inputs = out[it->second].inputs;
        inputs.insert(inputs.end(), item.inputs.begin(), item.inputs.end());
        continue;
      }
      first.emplace(key, out.size());
    }
    out.push_back(std::move(item));
  }
  return out;
}

const CLI::Validator kFinite(
    [](std::string& text) -> std::string {
      double v = 0;
      if (!CLI::detail::lexical_cast(text, v) || !std::isfinite(v))
        return "expected a finite number, got '" + text + "'";
      return {};
    },
    "");

CLI::Validator checked_by(std::function<void(const std::string&)> parse, std::string description) {
  return CLI::Validator(
      [parse = std::move(parse)](std::string& text) -> std::string {
        try {
          parse(text);
        } catch (const Error& e) {
          return e.what();
        }
        return {};
      },
      std::move(description));
}

std::string vec3_text(const Vec3& v) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%g,%g,%g", v.x, v.y, v.z);
  return buf;
}

void add_tls_client_options(CLI::App& app, TlsClientOptions& tls, const std::string& group) {
  const auto implies_tls = [&tls](const std::string&) { tls.enabled = true; };
  app.add_flag("--tls", tls.enabled, "TLS, verifying the server's certificate and its name (--host)")->group(group);
  app.add_option("--tls-ca", tls.ca_file, "PEM CA certificates to trust instead of the system's (implies --tls)")
      ->type_name("FILE")->each(implies_tls)->group(group);
  app.add_option("--tls-name", tls.server_name, "Name the certificate must carry, sent as SNI (default: --host)")
      ->type_name("NAME")->each(implies_tls)->group(group);
}

CLI::Option* add_vec3_option(CLI::App& app, const std::string& name, Vec3& target, const std::string& help) {
  const std::string flag = name.substr(name.rfind(',') == std::string::npos ? 0 : name.rfind(',') + 1);
  return app
      .add_option_function<std::string>(
          name, [&target, flag](const std::string& text) { target = parse_vec3(text, flag); }, help)
      ->check(checked_by([flag](const std::string& text) { parse_vec3(text, flag); }, "X,Y,Z"))
      ->default_str(vec3_text(target));
}

int run_program(const char* program, int (*body)(int, char**), int argc, char** argv) {
  configure_allocator();  // a refusal only costs speed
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

}  // namespace fwvr
