// fwvr-client's JSON-lines log (client/stage_log.h) with hostile file names:
// the real server and client, an --out-prefix inside a folder whose name has
// a double quote, a backslash, a newline, a tab and non-ASCII letters; every
// log line must parse with nlohmann-json and give back the exact path of an
// image that exists. Before nlohmann the line was built with snprintf and
// such a name made invalid JSON.

#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/stage_log.h"
#include "tests/support/program_run.h"

namespace fs = std::filesystem;

using fwvr::testing::ServerProcess;

namespace {

std::string temp_dir() {
  const auto dir = fs::temp_directory_path() / ("fwvr_client_log_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir.string();
}

// Runs argv (no shell: the newline in the path stays one argument); exit code.
int run_argv(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

}  // namespace

TEST_CASE("fwvr-client's JSON log round-trips hostile image paths", "[cmd][json]") {
  const std::string hostile = temp_dir() + "/we\"ird\\ dir\nline\ttab Ødegård 頭部";
  fs::create_directories(hostile);
  const std::string prefix = hostile + "/view \"1\"";
  const std::string log = temp_dir() + "/stages.jsonl";

  ServerProcess server("--port 0 --phantom-size 16 --quiet");
  for (const char* coding : {"raw", "embedded"}) {
    INFO(coding);
    REQUIRE(run_argv({std::string(FWVR_BINARY_DIR) + "/client/fwvr-client", "--headless", "--port",
                      std::to_string(server.port), "--size", "16", "--levels", "1", "--coding", coding,
                      "--out-prefix", prefix, "--format", "pfm", "--log", log}) == 0);
    std::ifstream in(log);
    std::string line;
    int lines = 0, last_stage = -1;
    while (std::getline(in, line)) {
      INFO(line);
      const nlohmann::json j = nlohmann::json::parse(line);  // throws on invalid JSON
      const int stage = j.at("stage").get<int>();
      CHECK(stage == last_stage + 1);  // 0, 1, ...: the numbering of the file names
      last_stage = stage;
      const std::string image = j.at("image").get<std::string>();
      CHECK(image == prefix + "_v0_s" + std::to_string(stage) + ".pfm");
      CHECK(fs::exists(image));
      CHECK(j.at("view").get<int>() == 0);
      CHECK(j.at("bytes").get<uint64_t>() > 0);
      ++lines;
    }
    CHECK(lines >= 1);
    if (std::string(coding) == "raw") {
      CHECK(lines == 2);  // J = 1: the approximation and one refinement
    }
  }
}

TEST_CASE("stage_log_line: one line, JSON, strings escaped, bad UTF-8 replaced", "[json]") {
  fwvr::StageEvent e;
  e.request_id = 7;
  e.stage = 2;
  e.level = 1;
  e.bytes_received = 1234;
  e.ms_since_request = 12.34567;
  e.psnr_db = 41.237f;
  e.last = true;
  const std::string path = "a\"b\\c\nd\x01 é";
  const std::string line = fwvr::stage_log_line(3, e, path);
  CHECK(line.find('\n') == std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(line);
  CHECK(j["image"] == path);
  CHECK(j["view"] == 3);
  CHECK(j["request_id"] == 7);
  CHECK(j["stage"] == 2);
  CHECK(j["level"] == 1);
  CHECK(j["bytes"] == 1234);
  CHECK(j["ms_since_request"].get<double>() == Approx(12.346));
  CHECK(j["psnr_db"].get<double>() == Approx(41.24));
  CHECK(j["last"] == true);
  CHECK(line.rfind("{\"view\":3,", 0) == 0);  // field order kept (scripts/demo.sh reads it)
  CHECK(line.find("é") != std::string::npos);  // UTF-8 as it is, not \u escapes

  const std::string bad = fwvr::stage_log_line(0, e, "x\xff\xfey");
  const nlohmann::json b = nlohmann::json::parse(bad);
  CHECK(b["image"] == "x\xEF\xBF\xBD\xEF\xBF\xBDy");  // U+FFFD for each bad byte
}
