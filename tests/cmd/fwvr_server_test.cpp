// fwvr-server as an operator runs it (issue #11 defect 3, issue #10): out of
// file descriptors it backs off and logs once per interval, and serves again
// once descriptors are free; a port in use is reported before any spectrum
// is built, with exit code 2. The server is the real binary, started through
// the shell (ulimit) on 127.0.0.1.

#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>

#include "client/stream_client.h"
#include "server/method_choice.h"
#include "tests/support/program_run.h"

using namespace fwvr;
using namespace std::chrono_literals;

using fwvr::testing::ServerProcess;

namespace {

std::string server_binary() { return std::string(FWVR_BINARY_DIR) + "/server/fwvr-server"; }

std::string temp_path(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("fwvr_server_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// One whole fitted view, M = size, J = 1, of the dataset "phantom" of the
// server on `port` (its stage count depends on the coding).
ViewSummary fitted_view(uint16_t port, int size) {
  StreamClientOptions co;
  co.port = port;
  co.timeout = 20s;
  StreamClient c(co);
  c.connect();
  c.open_dataset("phantom");
  ViewParams p;
  p.size = size;
  p.levels = 1;
  p.fit = true;
  return c.render(p);
}

size_t count_of(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

}  // namespace

TEST_CASE("out of file descriptors: accept backs off, logs once per interval and serves again", "[cmd][hardening]") {
  // 36 descriptors above those the shell already has open (a CI runner may
  // pass down dozens): the server needs ~12 of its own; 60 held connections
  // take the rest and leave more in the listen backlog, so every accept
  // fails with EMFILE until they close.
  ServerProcess server("ulimit -n $(( $(ls /proc/$$/fd | wc -l) + 36 ));", "--port 0 --phantom-size 16 --hello-timeout 60 --quiet");
  boost::asio::io_context io;
  std::vector<std::unique_ptr<boost::asio::ip::tcp::socket>> held;
  for (int i = 0; i < 60; ++i) {
    auto s = std::make_unique<boost::asio::ip::tcp::socket>(io);
    s->connect({boost::asio::ip::make_address("127.0.0.1"), server.port});
    held.push_back(std::move(s));
  }
  // Time for a busy loop to show itself (the old server logged ~77,000 lines
  // a second here); the count below does not depend on this length.
  std::this_thread::sleep_for(1500ms);
  const std::string log = server.log();
  INFO(log.substr(0, 2000));
  const size_t lines = count_of(log, "accept failed");
  CHECK(lines >= 1);
  CHECK(lines <= 3);  // one per 5 s interval, plus its summary
  CHECK(log.find("Too many open files") != std::string::npos);
  held.clear();

  const ViewSummary v = fitted_view(server.port, 16);
  CHECK_FALSE(v.stages.empty());
  CHECK_FALSE(v.done.cancelled());
}

TEST_CASE("a port in use is reported before the spectra are built, with exit code 2", "[cmd][hardening]") {
  boost::asio::io_context io;
  boost::asio::ip::tcp::acceptor busy(io, {boost::asio::ip::make_address("127.0.0.1"), 0});
  const uint16_t port = busy.local_endpoint().port();
  const std::string err = temp_path("in_use");
  const std::string cmd = server_binary() + " --port " + std::to_string(port) + " --phantom-size 64 2>" + err;
  const int st = std::system(cmd.c_str());
  REQUIRE(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 2);
  const std::string log = read_text(err);
  INFO(log);
  CHECK(log.find("Address already in use") != std::string::npos);
  CHECK(log.find("building spectrum") == std::string::npos);  // nothing built before the bind
  CHECK(log.find("voxelising") == std::string::npos);
}

// The HEALTHCHECK of docker/Dockerfile, run as the container runs it (sh -c
// with FWVR_PORT and FWVR_TOKEN in the environment), against a server on
// 127.0.0.1 with a changed port and a token.
TEST_CASE("the Docker health check follows FWVR_PORT and FWVR_TOKEN", "[cmd][hardening]") {
  const std::string dockerfile = read_text(std::string(FWVR_SOURCE_DIR) + "/docker/Dockerfile");
  const std::string marker = "CMD [\"sh\", \"-c\", \"";
  const size_t at = dockerfile.find(marker);
  REQUIRE(at != std::string::npos);
  const size_t end = dockerfile.find("\"]", at);
  std::string script = dockerfile.substr(at + marker.size(), end - at - marker.size());
  for (size_t p; (p = script.find("\\\"")) != std::string::npos;) script.replace(p, 2, "\"");  // JSON \" -> "
  REQUIRE(script.find("$FWVR_PORT") != std::string::npos);

  ServerProcess server("", "--port 0 --phantom-size 16 --quiet --token s3cret --allow-plaintext-token");
  const auto check = [&](const std::string& port, const std::string& token) {
    const std::string file = temp_path("health.sh");
    std::ofstream(file) << script << "\n";
    const std::string cmd = "PATH=" + std::string(FWVR_BINARY_DIR) + "/client:$PATH FWVR_PORT=" + port +
                            " FWVR_TOKEN=" + token + " sh " + file + " >/dev/null 2>&1";
    const int st = std::system(cmd.c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  const std::string port = std::to_string(server.port);
  CHECK(check(port, "s3cret") == 0);
  CHECK(check(port, "wrong") != 0);
  CHECK(check(port, "") != 0);
  CHECK(check(std::to_string(server.port == 65535 ? 65534 : server.port + 1), "s3cret") != 0);
}

// Two servers on one spectrum cache (issue #11, scale-out): the second maps
// what the first built and saved, and serves views from it.
TEST_CASE("a second server on the same --spectrum-cache maps the first one's spectrum", "[cmd][spectrum_file]") {
  const std::string cache = temp_path("spectrum_cache");
  std::filesystem::remove_all(cache);
  ServerProcess first("", "--port 0 --phantom-size 24 --spectrum-cache " + cache);
  ServerProcess second("", "--port 0 --phantom-size 24 --spectrum-cache " + cache);
  INFO(first.log());
  INFO(second.log());
  CHECK(first.log().find("built, saved to the spectrum cache") != std::string::npos);
  CHECK(second.log().find("mapped from the spectrum cache") != std::string::npos);
  for (const uint16_t port : {first.port, second.port}) {
    const ViewSummary v = fitted_view(port, 32);
    CHECK_FALSE(v.stages.empty());
    CHECK_FALSE(v.done.cancelled());
  }
  std::filesystem::remove_all(cache);
}

// --health-port (issue #11, load balancers): a request gets "200 ready"
// with the dataset count; a probe that never sends its request is closed.
TEST_CASE("the health port answers 200 ready once the spectra are served", "[cmd][hardening]") {
  ServerProcess server("", "--port 0 --phantom-size 16 --quiet --health-port 0");
  char line[512];
  uint16_t health = 0;
  while (std::fgets(line, sizeof line, server.out)) {
    const std::string l = line;
    if (l.rfind("health on ", 0) == 0) {
      health = static_cast<uint16_t>(std::stoi(l.substr(l.rfind(':') + 1)));
      break;
    }
  }
  REQUIRE(health != 0);
  boost::asio::io_context io;
  boost::asio::ip::tcp::socket s(io);
  s.connect({boost::asio::ip::make_address("127.0.0.1"), health});
  const std::string request = "GET /health HTTP/1.0\r\n\r\n";
  boost::asio::write(s, boost::asio::buffer(request));
  std::string reply;
  boost::system::error_code ec;
  std::array<char, 256> buf{};
  for (size_t n; (n = s.read_some(boost::asio::buffer(buf), ec)) > 0 || !ec;) reply.append(buf.data(), n);
  CHECK(reply.rfind("HTTP/1.0 200 OK\r\n", 0) == 0);
  CHECK(reply.find("\r\n\r\nready 1 datasets") != std::string::npos);

  boost::asio::ip::tcp::socket silent(io);  // connects, sends nothing: closed after the 2 s deadline
  silent.connect({boost::asio::ip::make_address("127.0.0.1"), health});
  const auto t0 = std::chrono::steady_clock::now();
  const size_t n = silent.read_some(boost::asio::buffer(buf), ec);
  CHECK(n == 0);
  CHECK(ec == boost::asio::error::eof);
  CHECK(std::chrono::steady_clock::now() - t0 < 10s);
}

// --tolerance per dataset (docs/operations.md): the method is logged per
// dataset, a config file line sets one dataset's tolerance, and one that the
// memory cannot reach stops the server with exit code 2 naming the best.
TEST_CASE("fwvr-server --tolerance: method logged per dataset, unreachable ones refused", "[cmd][tolerance]") {
  const std::string config = temp_path("tolerance.conf");
  {
    std::ofstream c(config);
    c << "phantom = loose=24\ntolerance = loose=0.05\nphantom = tight=24\ntolerance = tight=1e-5\n";
  }
  {
    ServerProcess s("", "--port 0 --config " + config + " --spectrum-memory 1e8");
    StreamClientOptions co;
    co.port = s.port;
    co.timeout = 10s;
    StreamClient client(co);
    client.connect();
    const v1::DatasetInfo loose = client.open_dataset("loose");
    const v1::DatasetInfo tight = client.open_dataset("tight");
    CHECK(loose.tolerance() == 0.05);
    CHECK(tight.tolerance() == 1e-5);
    CHECK(loose.predicted_error() <= 0.05);
    CHECK(tight.predicted_error() <= 1e-5);
    CHECK(tight.predicted_error() < loose.predicted_error());
    CHECK(loose.kernels(0) != tight.kernels(0));
    const std::string log = read_text(s.err_path);
    INFO(log);
    CHECK(log.find("dataset loose: method ") != std::string::npos);
    CHECK(log.find("dataset tight: method ") != std::string::npos);
    CHECK(log.find("predicted error") != std::string::npos);
  }
  {
    // --tolerance on the command line replaces the file's lines (as for every
    // option): tight falls back to the default tolerance.
    ServerProcess s("", "--port 0 --config " + config + " --tolerance loose=0.2");
    StreamClientOptions co;
    co.port = s.port;
    co.timeout = 10s;
    StreamClient client(co);
    client.connect();
    CHECK(client.open_dataset("loose").tolerance() == 0.2);
    CHECK(client.open_dataset("tight").tolerance() == kDefaultTolerance);
  }
  const std::string err = temp_path("tolerance_refused");
  const std::string cmd = server_binary() + " --port 0 --phantom-size 24 --tolerance 1e-8 2>" + err;
  const int st = std::system(cmd.c_str());
  REQUIRE(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 2);
  const std::string log = read_text(err);
  INFO(log);
  CHECK(log.find("best reachable") != std::string::npos);
}

namespace {

// A client that asks for a dataset that does not exist (one warning line).
void provoke_warning(uint16_t port) {
  StreamClientOptions co;
  co.port = port;
  co.timeout = 10s;
  StreamClient c(co);
  c.connect();
  v1::ClientMessage m;
  m.mutable_open_dataset()->set_name("nonesuch");
  c.send(m);
  for (int i = 0; i < 100; ++i) {
    const auto reply = c.read_message(100ms);
    if (reply && reply->has_error()) break;
  }
  c.close();
}

// Waits up to 5 s for `text` in the server's stderr.
bool log_shows(const ServerProcess& server, const std::string& text) {
  for (int i = 0; i < 500; ++i) {
    if (server.log().find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

}  // namespace

TEST_CASE("fwvr-server logs each preprocessing step at info, in order", "[cmd][log]") {
  ServerProcess server("", "--port 0 --phantom-size 16");
  const std::string log = server.log();  // startup lines are written before "listening on"
  INFO(log);
  const char* steps[] = {"step 1/5 load", "step 2/5 plan (load took", "step 3/5 pad (plan took",
                         "step 4/5 fft (pad took", "step 5/5 store (fft took", "done (store took"};
  size_t at = 0;
  for (const char* s : steps) {
    INFO(s);
    const size_t p = log.find(std::string("info [spectrum] dataset phantom: ") + s);
    CHECK(p != std::string::npos);
    CHECK(p >= at);
    if (p != std::string::npos) at = p;
  }
}

TEST_CASE("fwvr-server --log-level and --quiet: what each level shows, a bad level exits 2", "[cmd][log]") {
  struct Case {
    const char* args;
    bool info;     // startup step lines shown
    bool warning;  // a client's bad request shown
  };
  const Case cases[] = {
      {"--log-level trace", true, true}, {"--log-level debug", true, true}, {"--log-level info", true, true},
      {"--log-level warn", false, true}, {"--quiet", false, true},          {"--log-level error", false, false},
      {"--log-level off", false, false}, {"--quiet --log-level info", true, true},  // a given level wins
  };
  for (const Case& c : cases) {
    INFO(c.args);
    ServerProcess server("", std::string("--port 0 --phantom-size 16 ") + c.args);
    CHECK((server.log().find("step 2/5 plan") != std::string::npos) == c.info);
    CHECK((server.log().find(" info ") != std::string::npos) == c.info);
    provoke_warning(server.port);
    if (c.warning) {
      CHECK(log_shows(server, "warning [session] session 1 "));
      CHECK(log_shows(server, "no dataset named 'nonesuch'"));
    } else {
      std::this_thread::sleep_for(300ms);  // time for a line that must not come
      CHECK(server.log().empty());
    }
  }
  const std::string err = temp_path("bad_level");
  for (const char* bad : {"loud", "INFO", "warning"}) {
    INFO(bad);
    const std::string cmd = server_binary() + " --port 0 --phantom-size 16 --log-level '" + bad + "' 2>" + err;
    const int st = std::system(cmd.c_str());
    REQUIRE(WIFEXITED(st));
    CHECK(WEXITSTATUS(st) == 2);
    CHECK(read_text(err).find("trace|debug|info|warn|error|off") != std::string::npos);
  }
}
