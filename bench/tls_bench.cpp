// What TLS costs a view (issue #11; docs/results.md "TLS"): one in-process
// phantom registry behind three StreamServers on 127.0.0.1, one plaintext
// and two TLS (an ECDSA P-256 and an RSA 2048 certificate, made with the
// openssl command in a temp folder at start, tests/support/test_certificates.h),
// measured side by side in one run, plaintext and TLS interleaved rep by rep.
//
//   fwvr-tls-bench [--reps 15] [--sizes 64,256,1024] [--out tls.csv]
//
// Per key, coding and view size M, medians over the reps of:
//   connect_ms  a fresh connection: TCP connect + (TLS handshake) + hello exchange
//   view_ms     one whole view on a connection kept open (open once, then
//               request -> ViewDone), its frames inside TLS records or not
// and from them, pairing each rep's TLS measurement with the plaintext one
// of the same rep (taken within milliseconds, under the same load):
//   handshake_ms        = median over reps of (tls connect_ms - plain connect_ms)
//   handshake_min_ms    = min tls connect_ms - min plain connect_ms
//   handshake_per_view  = handshake_ms / median plain view_ms (what a
//                         connection per view adds, in plaintext views)
//   view_ratio          = median over reps of tls view_ms / plain view_ms
//                         (encryption and record framing of the stream)
//   view_ratio_min      = min tls view_ms / min plain view_ms
//   MB/s                = view bytes / median view_ms (10^6 bytes per second)
// Bytes per view are the client's frames (prefixes included), the same with
// and without TLS (TLS records add ~22-29 bytes per 16 kB record on top).

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bench/csv.h"
#include "client/stream_client.h"
#include "common/cli.h"
#include "common/fft.h"
#include "common/timing.h"
#include "server/phantom.h"
#include "server/stream_server.h"
#include "tests/support/test_certificates.h"

#include <unistd.h>

using namespace fwvr;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// View `rep` of a run: the direction turns with the rep, so every view is
// computed and coded afresh (the server reuses its last coded stream for the
// same view, and a client holding a stream would resume it).
ViewParams view_of(int size, const std::string& coding, int rep) {
  ViewParams p;
  p.direction = {0.3 + 0.05 * rep, 1, 0.2};
  p.resume = false;
  p.size = size;
  p.levels = 3;
  p.fit = true;
  p.coding = coding;
  return p;
}

struct Side {
  std::string name;                 // plain, ec256, rsa2048
  std::unique_ptr<StreamServer> server;
  StreamClientOptions client;
};

int run(int argc, char** argv) {
  int reps = 15, phantom = 128;
  std::string sizes_text = "64,256,1024", out;
  CLI::App app{"fwvr-tls-bench: TLS handshake and stream cost per view, against plaintext in the same run.",
               "fwvr-tls-bench"};
  setup_app(app);
  app.add_option("--reps", reps, "Repetitions per measurement (medians)")->check(CLI::Range(3, 1000));
  app.add_option("--sizes", sizes_text, "View sizes M, comma-separated");
  app.add_option("--phantom-size", phantom, "Phantom size N^3")->check(CLI::Range(16, 256));
  app.add_option("--out", out, "CSV file (default: stdout)");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  std::vector<int> sizes;
  {
    std::stringstream ss(sizes_text);
    for (std::string t; std::getline(ss, t, ',');) {
      const int m = std::stoi(t);
      require(m >= 8 && m <= 2048 && m % 8 == 0, "--sizes: each M must be a multiple of 8 in [8, 2048]");
      sizes.push_back(m);
    }
  }

  init_fft();
  const std::string dir = "/tmp/fwvr_tls_bench_" + std::to_string(::getpid());
  const auto ec = fwvr::testing::make_test_certificates(dir + "/ec");
  const auto rsa = fwvr::testing::make_test_certificates(dir + "/rsa", true);
  auto registry = std::make_shared<DatasetRegistry>();
  SpectrumOptions so;
  so.threads = 2;
  registry->add("phantom", voxelise_phantom({phantom, phantom, phantom}), so);

  std::vector<Side> sides;
  for (const auto& [name, certs] : {std::pair<std::string, const fwvr::testing::TestCertificates*>{"plain", nullptr},
                                    {"ec256", &ec}, {"rsa2048", &rsa}}) {
    StreamServerOptions o;
    o.port = 0;
    o.workers = 1;  // one compute thread: views of all sides cost the same CPU
    o.max_requests_per_second = 1e6;
    o.request_burst = 1e6;
    o.log_level = LogLevel::off;
    if (certs) {
      o.tls_cert_file = certs->server_cert;
      o.tls_key_file = certs->server_key;
    }
    Side s;
    s.name = name;
    s.server = std::make_unique<StreamServer>(registry, o);
    s.server->start();
    s.client.port = s.server->port();
    s.client.timeout = std::chrono::seconds(120);
    if (certs) {
      s.client.tls.enabled = true;
      s.client.tls.ca_file = certs->ca_cert;
    }
    sides.push_back(std::move(s));
  }

  CsvFile csv(out,
              "key,coding,M,reps,view_bytes,plain_connect_ms,tls_connect_ms,handshake_ms,handshake_min_ms,plain_view_ms,"
              "tls_view_ms,handshake_per_view,view_ratio,view_ratio_min,plain_MBps,tls_MBps",
              "TLS cost per view");
  for (const std::string coding : {"embedded", "raw"}) {
    for (const int m : sizes) {
      // Connections kept open for the view times, one per side.
      std::vector<std::unique_ptr<StreamClient>> warm;
      for (auto& s : sides) {
        warm.push_back(std::make_unique<StreamClient>(s.client));
        warm.back()->connect();
        warm.back()->open_dataset("phantom");
        warm.back()->render(view_of(m, coding, -1));  // plans, caches and the TCP window warmed once
      }
      std::vector<std::vector<double>> connect_ms(sides.size()), view_ms(sides.size());
      uint64_t bytes = 0;
      for (int r = 0; r < reps; ++r) {
        // Interleaved, the first side rotating with the rep: the machine's
        // load hits every side alike, and no side always finds the spectrum
        // in the cache where the previous side's view of the same direction left it.
        for (size_t k = 0; k < sides.size(); ++k) {
          const size_t i = (k + static_cast<size_t>(r)) % sides.size();
          {
            const auto t0 = SteadyClock::now();
            StreamClient fresh(sides[i].client);
            fresh.connect();
            connect_ms[i].push_back(ms_since(t0));
          }  // closed before the view below
          const auto t1 = SteadyClock::now();
          const ViewSummary v = warm[i]->render(view_of(m, coding, r));
          view_ms[i].push_back(ms_since(t1));
          bytes = v.bytes_received;
        }
      }
      const double plain_connect = median(connect_ms[0]), plain_view = median(view_ms[0]);
      for (size_t i = 1; i < sides.size(); ++i) {
        const double c = median(connect_ms[i]), v = median(view_ms[i]);
        // Paired: each rep's TLS time against the plaintext time of the same
        // rep (seconds apart, under the same load), then the median; and the
        // minima, the least disturbed run of each side.
        std::vector<double> extra, ratio;
        for (int r = 0; r < reps; ++r) {
          extra.push_back(connect_ms[i][r] - connect_ms[0][r]);
          ratio.push_back(view_ms[i][r] / view_ms[0][r]);
        }
        const auto lowest = [](const std::vector<double>& x) { return *std::min_element(x.begin(), x.end()); };
        csv.row("%s,%s,%d,%d,%llu,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.1f,%.1f", sides[i].name.c_str(),
                coding.c_str(), m, reps, static_cast<unsigned long long>(bytes), plain_connect, c, median(extra),
                lowest(connect_ms[i]) - lowest(connect_ms[0]), plain_view, v, median(extra) / plain_view,
                median(ratio), lowest(view_ms[i]) / lowest(view_ms[0]), bytes / plain_view / 1e3, bytes / v / 1e3);
      }
    }
  }
  for (auto& s : sides) s.server->stop(200);
  std::filesystem::remove_all(dir);  // the test keys
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-tls-bench", run, argc, argv); }
