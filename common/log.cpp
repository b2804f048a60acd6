#include "common/log.h"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_sinks.h>

#include <algorithm>

#include "common/error.h"

namespace fwvr {
namespace {

constexpr const char* kPattern = "%Y-%m-%dT%H:%M:%S.%eZ %l [%n] %v";

std::unique_ptr<spdlog::formatter> make_formatter(const char* eol) {
  return std::make_unique<spdlog::pattern_formatter>(kPattern, spdlog::pattern_time_type::utc, eol);
}

// spdlog's logger with the message escaped before it reaches the sinks:
// sink_it_ is the one point every message of every level passes.
class EscapingLogger final : public spdlog::logger {
 public:
  using spdlog::logger::logger;

  std::shared_ptr<spdlog::logger> clone(std::string name) override {
    auto copy = std::make_shared<EscapingLogger>(*this);
    copy->name_ = std::move(name);
    return copy;
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    const std::string escaped = escape_log_text(std::string_view(msg.payload.data(), msg.payload.size()));
    spdlog::details::log_msg copy(msg);
    copy.payload = spdlog::string_view_t(escaped.data(), escaped.size());
    spdlog::logger::sink_it_(copy);
  }
};

}  // namespace

std::string escape_log_text(std::string_view text, std::size_t max_bytes) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(std::min(text.size(), max_bytes) + 16);
  std::size_t i = 0;
  for (; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    char escaped[4];
    std::size_t n = 2;
    escaped[0] = '\\';
    if (c == '\\') {
      escaped[1] = '\\';
    } else if (c == '\n') {
      escaped[1] = 'n';
    } else if (c == '\r') {
      escaped[1] = 'r';
    } else if (c == '\t') {
      escaped[1] = 't';
    } else if (c >= 0x20 && c < 0x7f) {
      escaped[0] = static_cast<char>(c);
      n = 1;
    } else {
      escaped[1] = 'x';
      escaped[2] = kHex[c >> 4];
      escaped[3] = kHex[c & 15];
      n = 4;
    }
    if (out.size() + n > max_bytes) break;
    out.append(escaped, n);
  }
  if (i < text.size()) out += "...[+" + std::to_string(text.size() - i) + " bytes]";
  return out;
}

LogLevel parse_log_level(std::string_view name) {
  if (name == "trace") return LogLevel::trace;
  if (name == "debug") return LogLevel::debug;
  if (name == "info") return LogLevel::info;
  if (name == "warn") return LogLevel::warn;
  if (name == "error") return LogLevel::err;
  if (name == "off") return LogLevel::off;
  throw Error("--log-level must be one of " + std::string(kLogLevelNames) + ", got '" +
              escape_log_text(name, 64) + "'");
}

spdlog::sink_ptr stderr_log_sink() {
  static const spdlog::sink_ptr sink = [] {
    // stderr_sink_mt writes and flushes each line under its own mutex.
    auto s = std::make_shared<spdlog::sinks::stderr_sink_mt>();
    s->set_formatter(make_formatter("\n"));
    return s;
  }();
  return sink;
}

std::shared_ptr<spdlog::logger> make_logger(std::string component, LogLevel level, spdlog::sink_ptr sink) {
  auto logger = std::make_shared<EscapingLogger>(std::move(component), sink ? std::move(sink) : stderr_log_sink());
  logger->set_level(level);
  logger->flush_on(LogLevel::trace);  // a log read while the process runs (tests, tail -f) is complete
  return logger;
}

// ---- LogCapture -----------------------------------------------------------------

LogCapture::LogCapture() { set_formatter_(make_formatter("")); }

void LogCapture::sink_it_(const spdlog::details::log_msg& msg) {
  spdlog::memory_buf_t line;
  formatter_->format(msg, line);
  lines_.emplace_back(line.data(), line.size());
}

std::vector<std::string> LogCapture::lines() {
  std::lock_guard lock(mutex_);
  return lines_;
}

std::size_t LogCapture::count(std::string_view text) {
  std::lock_guard lock(mutex_);
  std::size_t n = 0;
  for (const std::string& l : lines_) n += l.find(text) != std::string::npos;
  return n;
}

// ---- LogRateLimit ---------------------------------------------------------------

bool LogRateLimit::admit(Clock::time_point now, std::uint64_t& suppressed) {
  suppressed = 0;
  if (!started_ || now - window_start_ >= interval_) {
    started_ = true;
    window_start_ = now;
    in_window_ = 0;
  }
  if (in_window_ >= lines_) {
    ++suppressed_;
    return false;
  }
  ++in_window_;
  suppressed = take_suppressed();
  return true;
}

std::uint64_t LogRateLimit::take_suppressed() {
  const std::uint64_t n = suppressed_;
  suppressed_ = 0;
  return n;
}

// ---- StepProgress ---------------------------------------------------------------

StepProgress::StepProgress(std::shared_ptr<spdlog::logger> logger, std::string what, std::vector<std::string> steps)
    : logger_(std::move(logger)), what_(std::move(what)), steps_(std::move(steps)), start_(Clock::now()),
      step_start_(start_) {}

void StepProgress::step(std::string_view name) {
  const auto now = Clock::now();
  std::string index = "?";
  for (std::size_t i = 0; i < steps_.size(); ++i)
    if (steps_[i] == name) index = std::to_string(i + 1);
  const double previous_ms = std::chrono::duration<double, std::milli>(now - step_start_).count();
  if (current_.empty())
    logger_->info("{}: step {}/{} {}", what_, index, steps_.size(), name);
  else
    logger_->info("{}: step {}/{} {} ({} took {:.0f} ms)", what_, index, steps_.size(), name, current_, previous_ms);
  current_ = name;
  step_start_ = now;
}

void StepProgress::done() {
  const auto now = Clock::now();
  const double step_ms = std::chrono::duration<double, std::milli>(now - step_start_).count();
  const double total_ms = std::chrono::duration<double, std::milli>(now - start_).count();
  if (current_.empty())
    logger_->info("{}: done in {:.0f} ms", what_, total_ms);
  else
    logger_->info("{}: done ({} took {:.0f} ms), {:.0f} ms in all", what_, current_, step_ms, total_ms);
  current_.clear();
}

}  // namespace fwvr
