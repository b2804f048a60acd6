#pragma once
// Running a built program as a user would, for the tests of tests/cmd: the
// command through the shell, stdout and stderr together, the exit code.

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

namespace fwvr::testing {

struct ProgramRun {
  int status = -1;     // exit code; -1 when the program did not exit normally (or popen failed)
  std::string output;  // stdout and stderr
};

// Runs `command` (a shell command line) with stderr joined to stdout.
inline ProgramRun run_program(const std::string& command) {
  ProgramRun r;
  FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  std::array<char, 4096> buf{};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  const int st = pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// fwvr-render (FWVR_BINARY_DIR/render/fwvr-render) with `args`.
inline ProgramRun run_render(const std::string& args) {
  return run_program(std::string(FWVR_BINARY_DIR) + "/render/fwvr-render " + args);
}

// <tmp>/<folder>_<pid>/<name>, the folder created: one folder per process,
// since clones on one machine run the same test at once.
inline std::string temp_path(const std::string& folder, const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / (folder + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

// fwvr-server started by `sh -c "echo pid $$; <prefix> exec fwvr-server
// ARGS 2>ERR"` (prefix: e.g. a ulimit), in the background; its pid and port
// come from its stdout ("pid N", then "listening on A:P"), stderr goes to a
// file of its own (log()). SIGTERM at the end. Throws std::runtime_error when
// the server exits before it listens.
struct ServerProcess {
  ServerProcess(const std::string& prefix, const std::string& args) {
    static int made = 0;
    err_path = temp_path("server_process", "stderr_" + std::to_string(++made));
    const std::string cmd = "echo pid $$; " + prefix + " exec " + std::string(FWVR_BINARY_DIR) +
                            "/server/fwvr-server " + args + " 2>" + err_path;
    out = popen(cmd.c_str(), "r");
    if (out == nullptr) throw std::runtime_error("popen failed: " + cmd);
    std::array<char, 512> line{};
    while (fgets(line.data(), line.size(), out)) {
      const std::string l = line.data();
      if (l.rfind("pid ", 0) == 0) pid = static_cast<pid_t>(std::stol(l.substr(4)));
      if (l.find("listening on ") != std::string::npos) {
        port = static_cast<uint16_t>(std::stoi(l.substr(l.rfind(':') + 1)));
        break;
      }
    }
    if (pid <= 0 || port == 0) throw std::runtime_error("fwvr-server " + args + " did not start: " + log());
  }
  explicit ServerProcess(const std::string& args) : ServerProcess("", args) {}
  ~ServerProcess() {
    if (pid > 0) ::kill(pid, SIGTERM);
    if (out) pclose(out);
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  // What the server wrote to stderr so far.
  std::string log() const {
    std::ifstream f(err_path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }

  FILE* out = nullptr;
  pid_t pid = -1;
  uint16_t port = 0;
  std::string err_path;
};

}  // namespace fwvr::testing
