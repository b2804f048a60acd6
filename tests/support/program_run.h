#pragma once
// Running a built program as a user would, for the tests of tests/cmd: the
// command through the shell, stdout and stderr together, the exit code.

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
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

}  // namespace fwvr::testing
