// common/log.h: the escaping every logger applies, the level names, the
// per-session rate limit and the step progress lines.

#include <catch2/catch.hpp>

#include <chrono>
#include <regex>
#include <string>

#include "common/error.h"
#include "common/log.h"

using namespace fwvr;
using Catch::Matchers::Contains;
using namespace std::chrono_literals;

TEST_CASE("escape_log_text: printable ASCII kept, everything else visible", "[log]") {
  CHECK(escape_log_text("plain text, 0-9 A-Z ~!") == "plain text, 0-9 A-Z ~!");
  CHECK(escape_log_text("a\nb") == "a\\nb");
  CHECK(escape_log_text("a\r\nb\tc") == "a\\r\\nb\\tc");
  CHECK(escape_log_text("\x1b[31mred\x1b[0m") == "\\x1b[31mred\\x1b[0m");
  CHECK(escape_log_text("back\\slash") == "back\\\\slash");  // so a typed "\n" is not an escaped newline
  CHECK(escape_log_text(std::string("nul\0here", 8)) == "nul\\x00here");
  CHECK(escape_log_text("\x7f\x80\xff") == "\\x7f\\x80\\xff");
  CHECK(escape_log_text("caf\xc3\xa9") == "caf\\xc3\\xa9");  // UTF-8 too: no C1 control can pass
  // Every output byte is printable ASCII, whatever the input.
  std::string all;
  for (int c = 0; c < 256; ++c) all += static_cast<char>(c);
  const std::string e = escape_log_text(all, 100000);
  for (const char c : e) CHECK((c >= 0x20 && c < 0x7f));
}

TEST_CASE("escape_log_text truncates after max_bytes with a marker, never inside an escape", "[log]") {
  CHECK(escape_log_text("abcdef", 4) == "abcd...[+2 bytes]");
  CHECK(escape_log_text("abcd", 4) == "abcd");
  // "ab" + "\x1b" is 6 bytes: with room for 5 the escape is dropped whole.
  CHECK(escape_log_text("ab\x1b" "c", 5) == "ab...[+2 bytes]");
  const std::string huge(60000, '\n');
  const std::string t = escape_log_text(huge);
  CHECK(t.size() <= kMaxLogMessageBytes + 20);
  CHECK_THAT(t, Contains("...[+" + std::to_string(60000 - kMaxLogMessageBytes / 2) + " bytes]"));
}

TEST_CASE("log levels: the six names, anything else refused naming them", "[log][invalid]") {
  CHECK(parse_log_level("trace") == LogLevel::trace);
  CHECK(parse_log_level("debug") == LogLevel::debug);
  CHECK(parse_log_level("info") == LogLevel::info);
  CHECK(parse_log_level("warn") == LogLevel::warn);
  CHECK(parse_log_level("error") == LogLevel::err);
  CHECK(parse_log_level("off") == LogLevel::off);
  for (const char* bad : {"", "INFO", "warning", "verbose", "3", "info "}) {
    INFO(bad);
    try {
      parse_log_level(bad);
      FAIL("accepted");
    } catch (const Error& e) {
      CHECK_THAT(e.what(), Contains("trace|debug|info|warn|error|off"));
    }
  }
}

TEST_CASE("a logger escapes every message, stamps UTC time, level and component, filters by level", "[log]") {
  auto capture = std::make_shared<LogCapture>();
  auto log = make_logger("session", LogLevel::info, capture);
  log->debug("not shown");
  log->info("client said {}", "hi\n2026-01-01T00:00:00.000Z error [server] forged\x1b[2J");
  log->warn(std::string("raw\rstring"));
  const auto lines = capture->lines();
  REQUIRE(lines.size() == 2);
  const std::regex stamp(R"(^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z info \[session\] client said hi\\n2026-01-01T00:00:00\.000Z error \[server\] forged\\x1b\[2J$)");
  CHECK(std::regex_match(lines[0], stamp));
  CHECK_THAT(lines[1], Contains("warning [session] raw\\rstring"));
  log->set_level(LogLevel::off);
  log->error("gone");
  CHECK(capture->lines().size() == 2);
}

TEST_CASE("LogRateLimit: N lines per window, the suppressed count handed to the next line", "[log]") {
  using Clock = LogRateLimit::Clock;
  LogRateLimit limit(3, 10s);
  const Clock::time_point t0{};
  std::uint64_t suppressed = 99;
  for (int i = 0; i < 3; ++i) {
    CHECK(limit.admit(t0 + std::chrono::seconds(i), suppressed));
    CHECK(suppressed == 0);
  }
  for (int i = 0; i < 5; ++i) CHECK_FALSE(limit.admit(t0 + 5s, suppressed));
  CHECK_FALSE(limit.admit(t0 + 9999ms, suppressed));
  // The window opened at t0 closes at t0 + 10 s: the next line carries the 6.
  CHECK(limit.admit(t0 + 10s, suppressed));
  CHECK(suppressed == 6);
  CHECK(limit.admit(t0 + 11s, suppressed));
  CHECK(suppressed == 0);
  CHECK(limit.admit(t0 + 12s, suppressed));
  CHECK_FALSE(limit.admit(t0 + 12s, suppressed));
  CHECK(limit.take_suppressed() == 1);  // the owner's summary at its end
  CHECK(limit.take_suppressed() == 0);
}

TEST_CASE("StepProgress: one line per step with its number and the previous step's time", "[log]") {
  auto capture = std::make_shared<LogCapture>();
  StepProgress progress(make_logger("spectrum", LogLevel::info, capture), "dataset ct", {"load", "pad", "fft"});
  progress.step("load");
  progress.step("pad");
  progress.step("other");
  progress.done();
  const auto lines = capture->lines();
  REQUIRE(lines.size() == 4);
  CHECK_THAT(lines[0], Contains("info [spectrum] dataset ct: step 1/3 load"));
  CHECK_THAT(lines[1], Contains("dataset ct: step 2/3 pad (load took "));
  CHECK_THAT(lines[2], Contains("dataset ct: step ?/3 other (pad took "));
  CHECK_THAT(lines[3], Contains("dataset ct: done (other took "));
  CHECK_THAT(lines[3], Contains(" ms in all"));
}
