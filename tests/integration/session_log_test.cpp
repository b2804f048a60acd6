// The server's log under hostile clients (issue #11 defect 5, issue #13): a
// client string cannot forge or colour a line, and one session cannot flood
// the log. In-process StreamServer (tests/support/stream_fixture.h), its log
// captured by a LogCapture sink (exactly the lines stderr would get). Every
// wait is bounded.

#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <regex>
#include <string>
#include <thread>

#include "client/stream_client.h"
#include "common/log.h"
#include "server/stream_server.h"
#include "tests/support/stream_fixture.h"

using namespace fwvr;
using namespace std::chrono_literals;
using Catch::Matchers::Contains;

namespace {

using fwvr::testing::TestServer;

// Waits (at most 10 s) until some line of the server's log contains `text`.
bool wait_for(const TestServer& s, const std::string& text) {
  for (int i = 0; i < 1000; ++i) {
    if (s.log->count(text) > 0) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

// The next ErrorReply (other messages skipped), within 10 s.
v1::ErrorReply next_error(StreamClient& c) {
  for (int i = 0; i < 100; ++i) {
    const auto m = c.read_message(100ms);
    if (m && m->has_error()) return m->error();
  }
  FAIL("no error reply");
  return {};
}

// A view request with the wavelet and kernel strings as given (ViewParams
// holds a parsed Wavelet, so the message is built here).
v1::ClientMessage view_with(const std::string& wavelet, const std::string& kernel, uint64_t id) {
  ViewParams p;
  p.size = 16;
  p.levels = 1;
  p.fit = true;
  p.coding = "raw";
  p.kernel = kernel;
  v1::ClientMessage m;
  *m.mutable_view_request() = make_view_request(p, id);
  m.mutable_view_request()->set_wavelet(wavelet);
  return m;
}

bool printable_ascii(const std::string& line) {
  return std::all_of(line.begin(), line.end(), [](char ch) { return ch >= 0x20 && ch < 0x7f; });
}

}  // namespace

TEST_CASE("a client string with newlines and escape sequences is logged escaped, once", "[stream][log][hardening]") {
  TestServer s;
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  // A wavelet name that would forge a second line and clear the terminal.
  const std::string forged_wavelet =
      "haar\n2026-12-18T00:00:00.000Z info [session] view session=1 forged\x1b[2J\x1b[31mRED\x1b[0m";
  c.send(view_with(forged_wavelet, "", 1));
  CHECK(next_error(c).code() == v1::ERROR_BAD_REQUEST);
  // A kernel name with CR LF and an OSC title sequence.
  c.send(view_with("haar", "kb6\r\n\x1b]0;owned\x07", 2));
  CHECK(next_error(c).code() == v1::ERROR_BAD_REQUEST);
  // A 60 KB name: the line is cut, not 60 KB long.
  c.send(view_with(std::string(60000, 'w'), "", 3));
  CHECK(next_error(c).code() == v1::ERROR_BAD_REQUEST);
  c.close();
  REQUIRE(wait_for(s, "wwwwwwww"));

  const auto lines = s.log->lines();
  INFO([&] {
    std::string all;
    for (const auto& l : lines) all += l.substr(0, 300) + "\n";
    return all;
  }());
  for (const std::string& l : lines) {
    CHECK(printable_ascii(l));  // no raw newline, CR, ESC, BEL anywhere
    CHECK(l.size() <= kMaxLogMessageBytes + 200);
    CHECK(std::regex_search(l, std::regex(R"(^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z )")));
  }
  const std::string escaped_wavelet =
      "haar\\n2026-12-18T00:00:00.000Z info [session] view session=1 forged\\x1b[2J\\x1b[31mRED\\x1b[0m";
  CHECK(s.log->count(escaped_wavelet) == 1);
  CHECK(s.log->count("forged") == 1);  // the string appears once, inside one line, not as a line of its own
  CHECK(s.log->count("kb6\\r\\n\\x1b]0;owned\\x07") == 1);
  CHECK(s.log->count("owned") == 1);
  CHECK(s.log->count("...[+") == 1);  // the 60 KB name, truncated with the marker
}

TEST_CASE("a flood of bad requests from one session is rate-limited, per session", "[stream][log][hardening]") {
  StreamServerOptions o;
  o.session_log_lines = 10;
  o.session_log_interval_s = 3600;  // one window for the whole test
  TestServer s(o);
  const auto flood = [&](int count) {
    StreamClient c(s.client());
    c.connect();
    for (int i = 0; i < count; ++i) {
      v1::ClientMessage m;
      m.mutable_open_dataset()->set_name("nope" + std::to_string(i));
      c.send(m);
    }
    for (int i = 0; i < count; ++i) REQUIRE(next_error(c).code() == v1::ERROR_UNKNOWN_DATASET);
    c.close();
  };
  flood(300);
  REQUIRE(wait_for(s, "suppressed 290 warning/error lines"));
  CHECK(s.log->count("error ERROR_UNKNOWN_DATASET") == 10);
  CHECK(s.log->count("suppressed") == 1);
  // Another session has its own allowance.
  flood(12);
  REQUIRE(wait_for(s, "suppressed 2 warning/error lines"));
  CHECK(s.log->count("error ERROR_UNKNOWN_DATASET") == 20);
  CHECK(s.log->lines().size() <= 30);
}

TEST_CASE("warn level (--quiet) drops the view lines and keeps the warnings", "[stream][log]") {
  StreamServerOptions o;
  o.log_level = LogLevel::warn;
  TestServer s(o);
  StreamClient c(s.client());
  c.connect();
  c.open_dataset("phantom");
  ViewParams p;
  p.size = 16;
  p.levels = 1;
  p.fit = true;
  c.render(p);
  c.send(view_with("nonesuch", "", 100));
  CHECK(next_error(c).code() == v1::ERROR_BAD_REQUEST);
  c.close();
  REQUIRE(wait_for(s, "unknown wavelet 'nonesuch'"));
  CHECK(s.log->count("view session=") == 0);
  CHECK(s.log->count(" info ") == 0);
  CHECK_THAT(s.log->lines().front(), Contains("warning [session] session "));
}
