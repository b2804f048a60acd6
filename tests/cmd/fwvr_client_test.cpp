// fwvr-client --headless as a user behind a load balancer runs it: with
// --retries it connects again after a back-off (client/reconnecting_client.h)
// until a server answers; without, a failed connection ends it at once with
// a clear error.

#include <catch2/catch.hpp>

#include <boost/asio/ip/tcp.hpp>

#include <chrono>
#include <future>
#include <string>
#include <thread>

#include "tests/support/program_run.h"

using fwvr::testing::ProgramRun;
using fwvr::testing::run_program;
using fwvr::testing::ServerProcess;

namespace {

// A loopback port nothing listens on (bound once by the kernel's choice, then released).
uint16_t free_port() {
  boost::asio::io_context io;
  boost::asio::ip::tcp::acceptor a(io, {boost::asio::ip::make_address("127.0.0.1"), 0});
  return a.local_endpoint().port();
}

std::string client_command(uint16_t port, const std::string& args) {
  return std::string(FWVR_BINARY_DIR) + "/client/fwvr-client --headless --host 127.0.0.1 --port " +
         std::to_string(port) + " --size 16 --levels 1 --timeout-ms 5000 " + args;
}

}  // namespace

TEST_CASE("fwvr-client without --retries: no server is an error at once", "[cmd]") {
  const ProgramRun r = run_program(client_command(free_port(), ""));
  INFO(r.output);
  CHECK(r.status != 0);
  CHECK(r.output.find("127.0.0.1") != std::string::npos);  // the message names the server it tried
}

TEST_CASE("fwvr-client --retries: a server that starts late still gets the view", "[cmd]") {
  const uint16_t port = free_port();
  // Back-off 50 ms doubling to 2 s, jittered by [0.5, 1): 20 retries wait at
  // least 14 s in all, far longer than the server below takes to start.
  auto client = std::async(std::launch::async, [port] { return run_program(client_command(port, "--retries 20")); });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the client's first tries find nothing
  ServerProcess server("--port " + std::to_string(port) + " --phantom-size 16 --quiet");
  const ProgramRun r = client.get();
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(r.output.find("view 0: phantom M=16") != std::string::npos);
}
