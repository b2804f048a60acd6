// Many clients against one in-process StreamServer on 127.0.0.1 (issue #11):
// view latency percentiles with N clients held at once, and a soak with the
// process RSS sampled once a second (malloc_trim on or off). CSV on stdout.
//
//   fwvr-clients-bench --clients 64 --views 5                 # latency
//   fwvr-clients-bench --clients 16 --soak 60 --trim 2        # RSS over time
//   fwvr-clients-bench --clients 16 --soak 60 --trim 0        # ... without trimming
//
// Every client: connect, open, then views of 256^2 (J = 3, random
// directions), one in four superseded at once by the next, until its count
// or the soak time is reached. Loopback only; every loop is bounded.

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "client/stream_client.h"
#include "common/cli.h"
#include "common/fft.h"
#include "common/timing.h"
#include "server/memory.h"
#include "server/phantom.h"
#include "server/stream_server.h"

using namespace fwvr;
using Clock = std::chrono::steady_clock;

namespace {

int run(int argc, char** argv) {
  int clients = 64, views = 5, phantom = 64;
  double soak = 0, trim = 2;
  CLI::App app{"fwvr-clients-bench: many clients held at once (latency percentiles) and an RSS soak.",
               "fwvr-clients-bench"};
  setup_app(app);
  app.add_option("--clients", clients, "Concurrent clients")->check(CLI::Range(1, 1024));
  app.add_option("--views", views, "Views per client")->check(CLI::Range(1, 100000));
  app.add_option("--soak", soak, "Seconds of RSS soak (0: none)")->check(kFinite)->check(CLI::Range(0.0, 3600.0));
  app.add_option("--trim", trim, "Server malloc_trim interval in seconds (0: never)")
      ->check(kFinite)->check(CLI::Range(0.0, 3600.0));
  app.add_option("--phantom-size", phantom, "Phantom size N^3")->check(CLI::Range(8, 256));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;

  init_fft();
  auto registry = std::make_shared<DatasetRegistry>();
  SpectrumOptions so;
  so.threads = 2;
  registry->add("phantom", voxelise_phantom({phantom, phantom, phantom}), so);
  StreamServerOptions o;
  o.port = 0;
  o.workers = 2;
  o.max_sessions = clients + 8;
  o.max_sessions_per_address = 0;  // every client is 127.0.0.1
  o.max_requests_per_second = 1000;
  o.request_burst = 1000;
  o.log_level = LogLevel::off;
  o.trim_interval_s = trim;
  StreamServer server(registry, o);
  server.start();
  const size_t rss_start = current_rss_bytes();

  std::mutex mutex;
  std::vector<double> latencies;  // ms, request sent -> ViewDone
  std::atomic<int> failures{0};
  std::atomic<uint64_t> done{0};
  std::atomic<bool> stop{false};
  std::vector<std::thread> threads;
  const auto t0 = Clock::now();
  for (int i = 0; i < clients; ++i) {
    threads.emplace_back([&, i] {
      try {
        StreamClientOptions co;
        co.port = server.port();
        co.timeout = std::chrono::seconds(120);
        StreamClient c(co);
        c.connect();
        c.open_dataset("phantom");
        std::mt19937 rng(static_cast<unsigned>(i));
        std::normal_distribution<double> n(0, 1);
        for (int k = 0; soak > 0 ? !stop.load() : k < views; ++k) {
          ViewParams p;
          p.direction = {n(rng), n(rng), n(rng) + 1e-3};
          p.size = 256;
          p.levels = 3;
          p.fit = true;
          if (k % 4 == 3) c.request_view(p);  // superseded by the next one at once
          p.direction = {n(rng), n(rng), n(rng) + 1e-3};
          const auto a = Clock::now();
          const ViewSummary v = c.render(p);
          const double ms = ms_since(a);
          if (v.stages.empty()) failures++;
          done++;
          std::lock_guard lock(mutex);
          latencies.push_back(ms);
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "client %d: %s\n", i, e.what());
        failures++;
      }
    });
  }
  if (soak > 0) {
    std::printf("t_s,rss_mib,views_done,budget_bytes_in_use,trim_interval_s\n");
    for (int s = 0; s <= static_cast<int>(soak); ++s) {
      std::this_thread::sleep_until(t0 + std::chrono::seconds(s));
      std::printf("%d,%.1f,%llu,%zu,%g\n", s, current_rss_bytes() / 1048576.0,
                  static_cast<unsigned long long>(done.load()), server.memory_in_use(), trim);
      std::fflush(stdout);
    }
    stop = true;
  }
  for (auto& t : threads) t.join();
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  // After the burst: the clients are gone; two trim intervals later.
  std::this_thread::sleep_for(std::chrono::duration<double>(trim > 0 ? 2 * trim + 0.5 : 1));
  const size_t rss_after = current_rss_bytes();
  server.stop();
  std::sort(latencies.begin(), latencies.end());
  const auto pct = [&](double q) {
    return latencies.empty() ? 0.0 : latencies[std::min(latencies.size() - 1, static_cast<size_t>(q * latencies.size()))];
  };
  std::printf("# clients,views,failures,wall_s,p50_ms,p90_ms,p99_ms,max_ms,rss_start_mib,rss_after_mib,trim_interval_s\n");
  std::printf("# %d,%zu,%d,%.1f,%.1f,%.1f,%.1f,%.1f,%.1f,%.1f,%g\n", clients, latencies.size(), failures.load(), wall,
              pct(0.5), pct(0.9), pct(0.99), latencies.empty() ? 0.0 : latencies.back(), rss_start / 1048576.0,
              rss_after / 1048576.0, trim);
  return failures.load() == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) { return run_program("fwvr-clients-bench", run, argc, argv); }
