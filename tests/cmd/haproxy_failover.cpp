// Scale-out on HAProxy (issue #11), end to end on loopback: three
// fwvr-server replicas on one spectrum cache (the first builds it, the others
// map it), HAProxy in TCP mode in front with HTTP health checks on each
// replica's --health-port, 64 clients (ReconnectingClient) rendering views
// through HAProxy, and one replica killed (SIGKILL) a third of the way in.
// Passes when every view of every client completes. Exit codes: 0 pass,
// 1 fail, 77 skipped (no haproxy on PATH).
//
// Usage: fwvr-haproxy-failover SERVER_BINARY WORK_DIR

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/ip/tcp.hpp>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "client/reconnecting_client.h"

namespace {

using namespace fwvr;
using namespace std::chrono_literals;

// A child process with its stdout on a pipe (read line by line) and its
// stderr in a file.
struct Child {
  pid_t pid = -1;
  FILE* out = nullptr;
  std::string err_path;

  Child(const std::vector<std::string>& argv, const std::string& err) : err_path(err) {
    int fds[2];
    if (::pipe(fds) != 0) throw std::runtime_error("pipe failed");
    pid = ::fork();
    if (pid < 0) throw std::runtime_error("fork failed");
    if (pid == 0) {
      ::dup2(fds[1], STDOUT_FILENO);
      const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (e >= 0) ::dup2(e, STDERR_FILENO);
      ::close(fds[0]);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execvp(args[0], args.data());
      std::_Exit(127);
    }
    ::close(fds[1]);
    out = ::fdopen(fds[0], "r");
  }
  // The port in the first stdout line starting with `prefix` ("... A:P").
  uint16_t port_after(const std::string& prefix) {
    char line[512];
    while (out && std::fgets(line, sizeof line, out)) {
      const std::string l = line;
      if (l.rfind(prefix, 0) == 0) return static_cast<uint16_t>(std::stoi(l.substr(l.rfind(':') + 1)));
    }
    return 0;
  }
  void kill_now() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
      pid = -1;
    }
  }
  ~Child() {
    if (pid > 0) {
      ::kill(pid, SIGTERM);
      ::waitpid(pid, nullptr, 0);
    }
    if (out) std::fclose(out);
  }
};

uint16_t free_port() {
  boost::asio::io_context io;
  boost::asio::ip::tcp::acceptor a(io, {boost::asio::ip::make_address("127.0.0.1"), 0});
  return a.local_endpoint().port();
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

int run(const std::string& server, const std::string& work) {
  if (std::system("command -v haproxy >/dev/null 2>&1") != 0) {
    std::printf("skipped: haproxy is not installed (apt-get install haproxy)\n");
    return 77;
  }
  std::filesystem::remove_all(work);
  std::filesystem::create_directories(work);
  const std::string cache = work + "/spectra";

  constexpr int kReplicas = 3;
  std::vector<std::unique_ptr<Child>> replicas;
  std::vector<uint16_t> ports, health;
  for (int r = 0; r < kReplicas; ++r) {
    replicas.push_back(std::make_unique<Child>(
        std::vector<std::string>{server, "--port", "0", "--health-port", "0", "--phantom-size", "32",
                                 "--spectrum-cache", cache, "--log-level", "info", "--workers", "1"},
        work + "/replica" + std::to_string(r) + ".log"));
    ports.push_back(replicas.back()->port_after("listening on "));
    health.push_back(replicas.back()->port_after("health on "));
    if (ports.back() == 0 || health.back() == 0) {
      std::printf("FAIL: replica %d did not start:\n%s\n", r, read_text(replicas.back()->err_path).c_str());
      return 1;
    }
  }
  if (read_text(work + "/replica1.log").find("mapped from the spectrum cache") == std::string::npos) {
    std::printf("FAIL: replica 1 did not map the spectrum replica 0 saved:\n%s\n",
                read_text(work + "/replica1.log").c_str());
    return 1;
  }

  const uint16_t front = free_port();
  {
    std::ofstream cfg(work + "/haproxy.cfg");
    cfg << "global\n  maxconn 1024\n"
           "defaults\n  mode tcp\n  timeout connect 2s\n  timeout client 60s\n  timeout server 60s\n"
           "  retries 2\n  option redispatch\n"
           "frontend fwvr\n  bind 127.0.0.1:" << front << "\n  default_backend replicas\n"
           "backend replicas\n  balance leastconn\n  option httpchk GET /health\n"
           "  http-check expect status 200\n  default-server inter 200ms fall 2 rise 1\n";
    for (int r = 0; r < kReplicas; ++r)
      cfg << "  server r" << r << " 127.0.0.1:" << ports[r] << " check port " << health[r] << "\n";
  }
  Child proxy({"haproxy", "-db", "-f", work + "/haproxy.cfg"}, work + "/haproxy.log");

  StreamClientOptions co;
  co.port = front;
  co.timeout = 10s;
  // HAProxy up, with its checks passed: a view through it.
  bool up = false;
  for (int i = 0; i < 100 && !up; ++i) {
    try {
      ReconnectingClient probe(co, "phantom", RetryPolicy{1, 0ms, 0ms});
      ViewParams p;
      p.size = 32;
      p.levels = 1;
      p.fit = true;
      up = !probe.render(p).stages.empty();
    } catch (const std::exception&) {
      std::this_thread::sleep_for(100ms);
    }
  }
  if (!up) {
    std::printf("FAIL: no view through HAProxy:\n%s\n", read_text(work + "/haproxy.log").c_str());
    return 1;
  }

  constexpr int kClients = 64, kViews = 6;
  std::atomic<int> done{0}, failed{0}, retried{0}, connections{0};
  std::mutex mu;
  std::string first_failure;
  std::vector<std::thread> threads;
  for (int c = 0; c < kClients; ++c) {
    threads.emplace_back([&, c] {
      ReconnectingClient client(co, "phantom", RetryPolicy{8, 50ms, 1000ms}, static_cast<unsigned>(c));
      for (int v = 0; v < kViews; ++v) {
        ViewParams p;
        p.direction = {1, 0.1 * c, 0.05 * v};
        p.size = 32;
        p.levels = 2;
        p.fit = true;
        try {
          const ViewSummary s = client.render(p);
          if (s.stages.empty() || s.done.cancelled()) throw std::runtime_error("empty or cancelled view");
          ++done;
        } catch (const std::exception& e) {
          ++failed;
          std::lock_guard lock(mu);
          if (first_failure.empty()) first_failure = e.what();
        }
      }
      retried += client.retried_views();
      connections += client.connections();
    });
  }
  // Kill one replica a third of the way through.
  while (done.load() + failed.load() < kClients * kViews / 3) std::this_thread::sleep_for(5ms);
  const int at_kill = done.load();
  replicas[1]->kill_now();
  for (auto& t : threads) t.join();

  std::printf("views completed %d of %d (%d failed); replica 1 killed after %d views; %d views retried; "
              "%d connections for %d clients\n",
              done.load(), kClients * kViews, failed.load(), at_kill, retried.load(), connections.load(), kClients);
  if (failed.load() != 0) {
    std::printf("FAIL: first failure: %s\n", first_failure.c_str());
    return 1;
  }
  if (retried.load() == 0) {  // the kill must have hit sessions, or nothing was tested
    std::printf("FAIL: no view needed a retry: the killed replica served no client\n");
    return 1;
  }
  std::filesystem::remove_all(cache);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: fwvr-haproxy-failover SERVER_BINARY WORK_DIR\n");
    return 2;
  }
  try {
    return run(argv[1], argv[2]);
  } catch (const std::exception& e) {
    std::printf("FAIL: %s\n", e.what());
    return 1;
  }
}
