// Every fwvr program's command line as a user meets it (issues #10 and #13):
// -h, --help and --version exit 0 on stdout, an unknown option exits 2 with
// CLI11's "not expected" text (never "needs a value"), a missing value exits
// 2. And the server started from a config file serves the same datasets with
// the same limits as the server started with the same options on the command
// line (both real binaries, compared through the protocol).

#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "client/stream_client.h"
#include "common/error.h"
#include "tests/support/program_run.h"

using namespace fwvr;
namespace fs = std::filesystem;

using fwvr::testing::ServerProcess;

namespace {

struct Run {
  int status = -1;
  std::string out, err;
};

std::string temp_dir() {
  const auto dir = fs::temp_directory_path() / ("fwvr_program_options_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir.string();
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs `binary args` with stdout and stderr captured apart (no display:
// the viewer must answer these before it opens a window).
Run run(const std::string& binary, const std::string& args) {
  const std::string dir = temp_dir();
  const std::string out = dir + "/out.txt", err = dir + "/err.txt";
  const std::string cmd = "DISPLAY= " + binary + " " + args + " >" + out + " 2>" + err + " </dev/null";
  const int st = std::system(cmd.c_str());
  Run r;
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  r.out = read_text(out);
  r.err = read_text(err);
  return r;
}

// project(fwvr VERSION x.y.z ...) read from the top CMakeLists.txt: the
// programs must print the version CMake has, not one of their own.
std::string cmake_version() {
  const std::string text = read_text(std::string(FWVR_SOURCE_DIR) + "/CMakeLists.txt");
  std::smatch m;
  REQUIRE(std::regex_search(text, m, std::regex(R"(project\(fwvr VERSION ([0-9.]+))")));
  return m[1];
}

struct Program {
  std::string name;  // as --version prints it
  std::string path;  // under the build folder
};

std::vector<Program> programs() {
  const std::string b = FWVR_BINARY_DIR;
  std::vector<Program> p = {
      {"fwvr-server", b + "/server/fwvr-server"},
      {"fwvr-render", b + "/render/fwvr-render"},
      {"fwvr-client", b + "/client/fwvr-client"},
  };
  if (fs::exists(b + "/client/viewer")) {  // FWVR_BUILD_VIEWER
    p.push_back({"fwvr-viewer", b + "/client/viewer/fwvr-viewer"});
    p.push_back({"fwvr-viewer-compare", b + "/tests/fwvr-viewer-compare"});
  }
  if (FWVR_HAVE_BENCH) {  // FWVR_BUILD_BENCH: every *_bench.cpp is a program (bench/ also holds the baselines)
    for (const auto& e : fs::directory_iterator(std::string(FWVR_SOURCE_DIR) + "/bench")) {
      const std::string stem = e.path().stem().string();
      if (e.path().extension() != ".cpp" || !stem.ends_with("_bench")) continue;
      std::string exe = "fwvr-" + stem;
      for (char& c : exe)
        if (c == '_') c = '-';
      p.push_back({exe, b + "/bench/" + exe});
    }
  }
  return p;
}

}  // namespace

TEST_CASE("every program: -h, --help, --version, an unknown option, a missing value", "[cmd][cli]") {
  const std::string version = cmake_version();
  const auto list = programs();
  CHECK(list.size() >= 3);
  for (const Program& p : list) {
    INFO(p.path);
    REQUIRE(fs::exists(p.path));
    std::string help_text;
    for (const char* flag : {"-h", "--help"}) {
      INFO(flag);
      const Run r = run(p.path, flag);
      CHECK(r.status == 0);
      CHECK(r.out.find("Usage: " + p.name) != std::string::npos);
      CHECK(r.out.find("--version") != std::string::npos);
      CHECK(r.err.empty());
      if (help_text.empty()) help_text = r.out;
      CHECK(r.out == help_text);  // -h and --help are the same
    }
    const Run v = run(p.path, "--version");
    CHECK(v.status == 0);
    CHECK(v.out == p.name + " " + version + "\n");

    const Run u = run(p.path, "--no-such-option");
    INFO(u.err);
    CHECK(u.status == 2);
    CHECK(u.err.find(p.name + ": The following argument was not expected: --no-such-option") != std::string::npos);
    CHECK(u.err.find("needs a value") == std::string::npos);
    CHECK(u.out.empty());
  }
}

TEST_CASE("missing values, ranges and help sections", "[cmd][cli]") {
  const std::string b = FWVR_BINARY_DIR;
  struct Case {
    std::string binary, args, message;
  };
  const Case cases[] = {
      {b + "/server/fwvr-server", "--port", "--port"},  // the value is missing
      {b + "/server/fwvr-server", "--port 70000", "--port"},
      {b + "/server/fwvr-server", "--pad nan", "finite"},
      {b + "/server/fwvr-server", "--phantom p=3", "--phantom"},
      {b + "/server/fwvr-server", "--volume nameless", "NAME=VALUE"},
      {b + "/server/fwvr-server", "--kernel sinc9", "sinc9"},
      {b + "/server/fwvr-server", "--config /nonexistent/fwvr.conf", "/nonexistent/fwvr.conf"},
      {b + "/render/fwvr-render", "--phantom 16 -o", "--output"},
      {b + "/render/fwvr-render", "--phantom 16", "--output"},  // required
      {b + "/render/fwvr-render", "--phantom 16 --fit --pixel 1 -o x.exr", "excludes"},
      {b + "/render/fwvr-render", "--phantom 16 --raw-type int16 -o x.exr", "--raw-dims"},
      {b + "/render/fwvr-render", "--phantom 16 --window 2 -o x.png", "--level"},
      {b + "/client/fwvr-client", "--list", "--headless"},  // required
      {b + "/client/fwvr-client", "--headless --format tiff", "--format"},
      {b + "/client/fwvr-client", "--headless --viewport 10", "WxH"},
      // --tolerance EPS is in (0, 1) everywhere (docs/method.md section 6).
      {b + "/server/fwvr-server", "--tolerance 0", "--tolerance"},
      {b + "/server/fwvr-server", "--tolerance 1", "in (0, 1)"},
      {b + "/server/fwvr-server", "--tolerance phantom=nan", "--tolerance phantom"},
      {b + "/server/fwvr-server", "--tolerance =1e-3", "--tolerance"},
      {b + "/server/fwvr-server", "--max-pad 0.1", "--max-pad"},
      {b + "/server/fwvr-server", "--spectrum-memory -1", "--spectrum-memory"},
      {b + "/render/fwvr-render", "--phantom 16 --tolerance 2 -o x.exr", "--tolerance"},
      {b + "/render/fwvr-render", "--phantom 16 --tolerance abc -o x.exr", "--tolerance"},
      {b + "/client/fwvr-client", "--headless --tolerance 0", "--tolerance"},
      {b + "/client/fwvr-client", "--headless --tolerance inf", "--tolerance"},
  };
  for (const Case& c : cases) {
    INFO(c.binary << " " << c.args);
    const Run r = run(c.binary, c.args);
    INFO(r.err);
    CHECK(r.status == 2);
    CHECK(r.err.find(c.message) != std::string::npos);
    CHECK(r.err.find("Run with --help") != std::string::npos);
  }
  // The sections of --help (option groups) and real defaults.
  const Run s = run(b + "/server/fwvr-server", "--help");
  for (const char* text : {"Datasets", "Spectrum", "Network", "Limits", "Link shaping", "--config", "7341", "0.2"})
    CHECK(s.out.find(text) != std::string::npos);
  const Run r = run(b + "/render/fwvr-render", "--help");
  for (const char* text : {"Input", "View", "Method", "Output", "-o,--output", "0,1,0", "es6"})
    CHECK(r.out.find(text) != std::string::npos);
  for (const Run& h : {s, r})
    for (const char* text : {"--tolerance", "--max-pad", "--spectrum-memory", "0.0001 unless"})
      CHECK(h.out.find(text) != std::string::npos);
  CHECK(run(b + "/client/fwvr-client", "--help").out.find("--tolerance") != std::string::npos);
  if (fs::exists(b + "/client/viewer")) {
    const std::string viewer = b + "/client/viewer/fwvr-viewer";
    CHECK(run(viewer, "--help").out.find("--tolerance") != std::string::npos);
    const Run bad = run(viewer, "--port 7341 --tolerance 0");
    INFO(bad.err);
    CHECK(bad.status == 2);
    CHECK(bad.err.find("--tolerance") != std::string::npos);
  }
  // A tolerance for a dataset the server does not have: exit 2, before any build.
  const Run unknown = run(b + "/server/fwvr-server", "--port 0 --phantom-size 16 --tolerance nosuch=1e-3");
  CHECK(unknown.status == 2);
  CHECK(unknown.err.find("no dataset is called 'nosuch'") != std::string::npos);
}

namespace {

// What a client can see of a server: its hello (limits) and every dataset's
// info (sizes, padding, storage, kernels, per-dataset limits), in order. The
// predicted error is left out of the text and appended to `predicted` when
// given: for two-byte storage it holds the encoding error the build measured,
// and FFTW_MEASURE may plan another FFT on each start, so it differs in the
// 5th digit between two equal servers (measured: 2.11136e-4 and 2.11143e-4).
std::string served(uint16_t port, const std::string& token, std::vector<double>* predicted = nullptr) {
  StreamClientOptions o;
  o.port = port;
  o.token = token;
  StreamClient client(o);
  client.connect();
  v1::ServerHello hello = client.server_hello();
  std::string text = hello.DebugString();
  for (const auto& d : client.list_datasets()) {
    v1::DatasetInfo info = client.open_dataset(d.name());
    if (predicted) predicted->push_back(info.predicted_error());
    info.clear_predicted_error();
    text += info.DebugString();
  }
  return text;
}

// A 6 x 5 x 4 float NRRD with a ramp, written by the test.
void write_nrrd(const std::string& path) {
  std::ofstream f(path, std::ios::binary);
  f << "NRRD0004\ntype: float\ndimension: 3\nsizes: 6 5 4\nspacings: 1 1 2\nencoding: raw\nendian: little\n\n";
  for (int i = 0; i < 6 * 5 * 4; ++i) {
    const float v = static_cast<float>(i % 7);
    f.write(reinterpret_cast<const char*>(&v), sizeof v);
  }
}

}  // namespace

TEST_CASE("the server from a config file serves what the same command line serves", "[cmd][cli]") {
  const std::string dir = temp_dir();
  const std::string vol = dir + "/small.nrrd";
  write_nrrd(vol);
  // The old "key = value" dialect, repeated keys apart from each other,
  // comments, a switch written as "measure = true"; TOML quoting for a path.
  const std::string conf = dir + "/server.conf";
  std::ofstream(conf) << "# fwvr-server test configuration\n"
                         "phantom = small=16\n"
                         "volume = ramp=" + vol + "\n"
                         "storage = half\n"
                         "max-image-size = 96\n"
                         "pad = 0.5   # more padding\n"
                         "phantom = tiny=8\n"
                         "volume = \"ramp2=" + vol + "\"\n"
                         "max-levels = 3\n"
                         "queue-cap = 1048576\n"
                         "max-rate = 12.5\n"
                         "token = s3cret\n"
                         "allow-plaintext-token = true\n"
                         "measure = true\n"
                         "quiet = true\n";
  const std::string same_flags = "--phantom small=16 --phantom tiny=8 --volume ramp=" + vol + " --volume ramp2=" + vol +
                                 " --storage half --max-image-size 96 --pad 0.5 --max-levels 3 --queue-cap 1048576"
                                 " --max-rate 12.5 --token s3cret --allow-plaintext-token --measure --quiet";
  std::string from_file, from_flags;
  std::vector<double> predicted_file, predicted_flags;
  {
    ServerProcess s("--port 0 --config " + conf);
    from_file = served(s.port, "s3cret", &predicted_file);
    StreamClientOptions no_token;
    no_token.port = s.port;
    StreamClient c(no_token);
    CHECK_THROWS_AS(c.connect(), Error);  // the token from the file is enforced
  }
  {
    ServerProcess s("--port 0 " + same_flags);
    from_flags = served(s.port, "s3cret", &predicted_flags);
  }
  INFO(from_file);
  CHECK(from_file == from_flags);
  REQUIRE(predicted_file.size() == 4);
  REQUIRE(predicted_flags.size() == 4);
  for (size_t i = 0; i < 4; ++i) {
    CHECK(predicted_file[i] > 0);
    // 1e-3 relative: 30x the run-to-run spread above, far below a changed method.
    CHECK(std::abs(predicted_file[i] - predicted_flags[i]) <= 1e-3 * predicted_flags[i]);
  }
  // Not vacuous: what the file asked for is there.
  CHECK(from_file.find("max_image_size: 96") != std::string::npos);
  CHECK(from_file.find("max_levels: 3") != std::string::npos);
  CHECK(from_file.find("max_requests_per_second: 12.5") != std::string::npos);
  CHECK(from_file.find("storage: \"half\"") != std::string::npos);
  for (const char* name : {"\"small\"", "\"tiny\"", "\"ramp\"", "\"ramp2\""})
    CHECK(from_file.find(std::string("name: ") + name) != std::string::npos);
  // The command line wins over the file.
  {
    ServerProcess s("--port 0 --config " + conf + " --max-image-size 64");
    CHECK(served(s.port, "s3cret").find("max_image_size: 64") != std::string::npos);
  }
  // A misspelt key in the file is an error, as on the command line.
  const std::string bad = dir + "/bad.conf";
  std::ofstream(bad) << "max-image-sise = 96\n";
  const Run r = run(std::string(FWVR_BINARY_DIR) + "/server/fwvr-server", "--port 0 --config " + bad);
  CHECK(r.status == 2);
  CHECK(r.err.find("max-image-sise") != std::string::npos);
}
