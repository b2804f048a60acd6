// common/cli.h over CLI11: exit codes and messages of the shared parse step,
// the validators, and the config reader's repeated keys.

#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "common/cli.h"
#include "common/error.h"

using namespace fwvr;

namespace {

struct Parsed {
  std::optional<int> code;
  std::string out, err;
};

// Parses `args` with `app`, capturing what CLI11 prints.
Parsed parse(CLI::App& app, std::vector<std::string> args) {
  args.insert(args.begin(), "prog");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  std::ostringstream out, err;
  auto* old_out = std::cout.rdbuf(out.rdbuf());
  auto* old_err = std::cerr.rdbuf(err.rdbuf());
  Parsed p;
  p.code = parse_command_line(app, static_cast<int>(argv.size()), argv.data());
  std::cout.rdbuf(old_out);
  std::cerr.rdbuf(old_err);
  p.out = out.str();
  p.err = err.str();
  return p;
}

struct Options {
  int size = 64;
  double pad = 0.2;
  Vec3 direction{0, 1, 0};
  std::vector<std::string> volumes;
  bool measure = false;
};

void bind(CLI::App& app, Options& o) {
  setup_app(app);
  app.add_option("--size", o.size, "size")->check(CLI::Range(2, 128))->group("View");
  app.add_option("--pad", o.pad, "pad")->check(kFinite)->check(CLI::Range(0.0, 4.0));
  add_vec3_option(app, "--direction", o.direction, "direction");
  app.add_option("--volume", o.volumes, "volumes");
  app.add_flag("--measure", o.measure, "measure");
}

std::string temp_file(const std::string& name, const std::string& text) {
  const auto path = std::filesystem::temp_directory_path() / ("fwvr_cli_test_" + std::to_string(::getpid()) + name);
  std::ofstream(path) << text;
  return path.string();
}

}  // namespace

TEST_CASE("values, defaults and the go-on result", "[cli]") {
  Options o;
  CLI::App app{"test", "prog"};
  bind(app, o);
  const Parsed p = parse(app, {"--size", "32", "--pad=0.5", "--direction", "1,0,0.5", "--measure"});
  CHECK_FALSE(p.code.has_value());
  CHECK(o.size == 32);
  CHECK(o.pad == 0.5);
  CHECK(o.direction.x == 1);
  CHECK(o.direction.z == 0.5);
  CHECK(o.measure);

  Options d;
  CLI::App defaults{"test", "prog"};
  bind(defaults, d);
  CHECK_FALSE(parse(defaults, {}).code.has_value());
  CHECK(d.size == 64);  // untouched: the struct's own default
}

TEST_CASE("help and version flags exit 0 on stdout", "[cli]") {
  for (const char* flag : {"-h", "--help"}) {
    Options o;
    CLI::App app{"test program", "prog"};
    bind(app, o);
    const Parsed p = parse(app, {flag});
    REQUIRE(p.code == 0);
    CHECK(p.out.find("--size") != std::string::npos);
    CHECK(p.out.find("View") != std::string::npos);  // the option group heading
    CHECK(p.out.find("64") != std::string::npos);    // the default, from the struct
    CHECK(p.out.find("0,1,0") != std::string::npos); // the Vec3 default
    CHECK(p.err.empty());
  }
  Options o;
  CLI::App app{"test", "prog"};
  bind(app, o);
  const Parsed p = parse(app, {"--version"});
  REQUIRE(p.code == 0);
  CHECK(p.out == std::string("prog ") + version() + "\n");
}

TEST_CASE("bad input exits 2 with CLI11's message on stderr", "[cli]") {
  struct Case {
    std::vector<std::string> args;
    const char* message;
  };
  const Case cases[] = {
      {{"--szie", "3"}, "not expected: --szie 3"},  // in command-line order
      {{"--bogus"}, "The following argument was not expected: --bogus"},
      {{"stray"}, "not expected: stray"},
      {{"--size"}, "--size"},  // a missing value
      {{"--size", "129"}, "--size"},
      {{"--size", "2x"}, "--size"},
      {{"--pad", "nan"}, "finite"},
      {{"--pad", "inf"}, "finite"},
      {{"--pad", "-1"}, "--pad"},
      {{"--direction", "nan,0,1"}, "direction"},
      {{"--direction", "1,2"}, "direction"},
  };
  for (const Case& c : cases) {
    Options o;
    CLI::App app{"test", "prog"};
    bind(app, o);
    const Parsed p = parse(app, c.args);
    INFO(c.args.front() << ": " << p.err);
    CHECK(p.code == 2);
    CHECK(p.err.find(c.message) != std::string::npos);
    CHECK(p.err.rfind("prog: ", 0) == 0);
    CHECK(p.err.find("Run with --help") != std::string::npos);
    CHECK(p.err.find("needs a value") == std::string::npos);
  }
}

TEST_CASE("checked_by reports the parse function's message", "[cli]") {
  CLI::Validator v = checked_by([](const std::string& t) { require(t == "ok", "not ok: '" + t + "'"); }, "");
  std::string good = "ok", bad = "no";
  CHECK(v(good).empty());
  CHECK(v(bad) == "not ok: 'no'");
  std::string nan = "nan", one = "1e3";
  CHECK_FALSE(kFinite(nan).empty());
  CHECK(kFinite(one).empty());
}

TEST_CASE("config file: repeated keys kept in order, command line wins", "[cli]") {
  const std::string file = temp_file("a.conf",
                                     "# old key = value lines\n"
                                     "volume = a=/x\n"
                                     "size = 16\n"
                                     "volume = b=/y   # comment\n"
                                     "measure = true\n"
                                     "pad = 0.5\n");
  {
    Options o;
    CLI::App app{"test", "prog"};
    bind(app, o);
    app.set_config("--config");
    app.config_formatter(std::make_shared<ConfigFile>());
    const Parsed p = parse(app, {"--config", file, "--pad", "1"});
    INFO(p.err);
    REQUIRE_FALSE(p.code.has_value());
    CHECK(o.volumes == std::vector<std::string>{"a=/x", "b=/y"});
    CHECK(o.size == 16);
    CHECK(o.measure);
    CHECK(o.pad == 1);  // the command line's
  }
  {
    // Plain CLI11 keeps only the first run of a key: the reason for ConfigFile.
    Options o;
    CLI::App app{"test", "prog"};
    bind(app, o);
    app.set_config("--config");
    REQUIRE_FALSE(parse(app, {"--config", file}).code.has_value());
    CHECK(o.volumes == std::vector<std::string>{"a=/x"});
  }
  {
    const std::string typo = temp_file("b.conf", "szie = 3\n");
    Options o;
    CLI::App app{"test", "prog"};
    bind(app, o);
    app.set_config("--config");
    app.config_formatter(std::make_shared<ConfigFile>());
    app.allow_config_extras(CLI::config_extras_mode::error);
    const Parsed p = parse(app, {"--config", typo});
    CHECK(p.code == 2);
    CHECK(p.err.find("szie") != std::string::npos);
  }
}
