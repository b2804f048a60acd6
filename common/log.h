#pragma once
// Logging for the server and the renderer, on spdlog (compiled Debian
// package, fmt external). One logger per component ("server", "session",
// "spectrum", "render"); each line is
//
//   2026-12-18T13:04:05.678Z warning [session] session 3 127.0.0.1:50412: ...
//
// (UTC time to the millisecond, spdlog's level name, the component, the
// message). Every fwvr logger escapes and truncates its message before any
// sink sees it (escape_log_text, the one place): a client-supplied string
// cannot forge a line, colour a terminal or make a line longer than
// kMaxLogMessageBytes. Loggers are not registered with spdlog's global
// registry, so two servers in one process (tests) keep their own sinks.

#include <spdlog/logger.h>
#include <spdlog/sinks/base_sink.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

namespace fwvr {

using LogLevel = spdlog::level::level_enum;

// Longest message kept, in bytes after escaping; the rest is replaced by
// "...[+K bytes]" (K input bytes dropped). The longest line the server
// writes itself (a view line) is about 300 bytes.
inline constexpr std::size_t kMaxLogMessageBytes = 1024;

// Printable ASCII (0x20..0x7e) is kept, except the backslash, written "\\";
// newline, carriage return and tab become "\n", "\r", "\t"; every other byte
// (control characters, ESC, DEL, bytes >= 0x80, so also UTF-8) becomes
// "\xNN" (two lower-case hex digits). The output is at most max_bytes plus
// the marker, and never cuts an escape in two.
std::string escape_log_text(std::string_view text, std::size_t max_bytes = kMaxLogMessageBytes);

// "trace", "debug", "info", "warn", "error", "off" (the --log-level values);
// anything else throws fwvr::Error naming them.
LogLevel parse_log_level(std::string_view name);
inline constexpr const char* kLogLevelNames = "trace|debug|info|warn|error|off";

// The process's stderr sink (thread-safe, flushes every line), shared by all
// loggers made without a sink of their own.
spdlog::sink_ptr stderr_log_sink();

// A logger named `component` writing lines at `level` and above to `sink`
// (null: stderr_log_sink()), escaping every message (see above).
std::shared_ptr<spdlog::logger> make_logger(std::string component, LogLevel level,
                                            spdlog::sink_ptr sink = nullptr);

// A sink that keeps the formatted lines (same pattern as stderr, without the
// newline), for tests.
class LogCapture final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  LogCapture();
  std::vector<std::string> lines();
  // Lines containing `text`.
  std::size_t count(std::string_view text);

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override;
  void flush_() override {}

 private:
  std::vector<std::string> lines_;
};

// At most `lines` lines per `interval` (a fixed window opened by the first
// line let through). A refused line is counted; the count is handed to the
// next line let through (to write a "suppressed K lines" summary first) or
// taken by the owner at its end. Not thread-safe: one per session, used on
// its strand.
class LogRateLimit {
 public:
  using Clock = std::chrono::steady_clock;
  LogRateLimit(int lines, Clock::duration interval) : lines_(lines), interval_(interval) {}
  // True when a line may be written at `now`; `suppressed` gets the lines
  // refused since the last one let through.
  bool admit(Clock::time_point now, std::uint64_t& suppressed);
  // Lines refused since the last one let through; resets the count.
  std::uint64_t take_suppressed();

 private:
  int lines_;
  Clock::duration interval_;
  Clock::time_point window_start_{};
  int in_window_ = 0;
  bool started_ = false;
  std::uint64_t suppressed_ = 0;
};

// Progress of a preprocessing run, one info line per step:
//   "<what>: step 2/5 pad (plan took 12 ms)"
// `steps` names every step in order (a step not in the list is still logged,
// as "step ?/N"); done() logs the last step's time and the total.
class StepProgress {
 public:
  StepProgress(std::shared_ptr<spdlog::logger> logger, std::string what, std::vector<std::string> steps);
  void step(std::string_view name);
  void done();

 private:
  using Clock = std::chrono::steady_clock;
  std::shared_ptr<spdlog::logger> logger_;
  std::string what_;
  std::vector<std::string> steps_;
  std::string current_;
  Clock::time_point start_, step_start_;
};

}  // namespace fwvr
