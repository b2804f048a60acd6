// fwvr-link-bench: progressive streaming over emulated slow links (paper,
// Table I), in-process server and client on 127.0.0.1. Never run by ctest.
//
// CSV sections on stdout (one header line each, "# " comments between):
//   stages:  per link (128 kbit/s, 1 Mbit/s) x latency (0, 50 ms), per stage
//            of one 256^2 J = 3 view: bytes so far, ms since the request,
//            the model bytes / rate + latency, and the client's reconstruction
//            time for the stage as a ratio to a bare 256^2 c2r;
//   compute: server per-view times (ViewDone) over unshaped views;
//   memory:  VmRSS of this process with 16 clients connected (the clients
//            only frame-decode, so the growth is the server's sessions).
// Options: --phantom N (default 128), --size M (256), --levels J (3),
// --wavelet W (haar), --views K (compute section, default 20).

#include <algorithm>
#include <cstdio>
#include <memory>
#include <numeric>
#include <thread>
#include <vector>

#include "bench/loopback_link.h"
#include "client/stream_client.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/image_synthesis.h"
#include "common/timing.h"
#include "server/memory.h"
#include "server/phantom.h"
#include "server/stream_server.h"

namespace {

using namespace fwvr;
using Clock = std::chrono::steady_clock;


double bare_c2r_ms(int size) {
  ImageSynthesiser synth(size);
  HalfSpectrum x(size);
  for (size_t i = 0; i < x.count(); ++i) x.data()[i] = cfloat(1.f / (1 + i % 17), 0.5f);
  Image out;
  synth.synthesise(x, out);
  const int runs = 50;
  const auto t0 = Clock::now();
  for (int i = 0; i < runs; ++i) synth.synthesise(x, out);
  return ms_since(t0) / runs;
}

int run(int argc, char** argv) {
  int phantom = 128, size = 256, levels = 3, views = 20;
  std::string wavelet_text = wavelet_name(kDefaultWavelet);
  CLI::App app{"fwvr-link-bench: views streamed over shaped loopback links.", "fwvr-link-bench"};
  setup_app(app);
  app.add_option("--phantom", phantom, "Phantom size N^3")->check(CLI::Range(8, 512));
  app.add_option("--size", size, "View size M")->check(CLI::Range(16, 2048));
  app.add_option("--levels", levels, "Wavelet levels J")->check(CLI::Range(1, 8));
  app.add_option("--wavelet", wavelet_text, "Wavelet: " + join_names(wavelet_names()))
      ->check(checked_by([](const std::string& t) { parse_wavelet(t); }, ""));
  app.add_option("--views", views, "Views per link")->check(CLI::Range(1, 10000));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  const Wavelet wavelet = parse_wavelet(wavelet_text);

  init_fft();
  auto registry = std::make_shared<DatasetRegistry>();
  registry->add("phantom", voxelise_phantom({phantom, phantom, phantom}), SpectrumOptions{});

  ViewParams p;
  p.direction = {1, 0.35, 0.2};
  p.size = size;
  p.levels = levels;
  p.wavelet = wavelet;
  p.fit = true;

  const double c2r = bare_c2r_ms(size);
  std::printf("# phantom %d^3, view %dx%d, J = %d, %s; bare c2r %d^2 = %.3f ms\n", phantom, size, size, levels,
              wavelet_name(wavelet).c_str(), size, c2r);
  std::printf("# whole 16-bit image: %d bytes\n", size * size * 2);
  std::printf("kbps,latency_ms,stage,level,bytes,ms,model_ms,ms_over_model,reconstruction_ms,reconstruction_over_c2r\n");
  for (double kbps : {128.0, 1000.0}) {
    for (double latency : {0.0, 50.0}) {
      bench::LoopbackLink link(registry, bench::quiet_server_options(kbps, latency), std::chrono::milliseconds(120000));
      const ViewSummary v = link.client().render(p);
      for (const StageEvent& e : v.stages) {
        const double model = static_cast<double>(e.bytes_received) * 8 / kbps + latency;
        std::printf("%.0f,%.0f,%d,%d,%llu,%.1f,%.1f,%.3f,%.3f,%.2f\n", kbps, latency, e.stage, e.level,
                    static_cast<unsigned long long>(e.bytes_received), e.ms_since_request, model,
                    e.ms_since_request / model, e.reconstruction_ms, e.reconstruction_ms / c2r);
      }
      std::fflush(stdout);
    }
  }

  {
    bench::LoopbackLink link(registry, bench::quiet_server_options());
    StreamClient& client = link.client();
    std::vector<double> slice, fwd, quant, total, recon;
    for (int i = 0; i < views; ++i) {
      ViewParams q = p;
      const double a = 0.3 * i;
      q.direction = {std::cos(a), std::sin(a), 0.2};
      const ViewSummary v = client.render(q);
      slice.push_back(v.done.slice_ms());
      fwd.push_back(v.done.fwd_ms());
      quant.push_back(v.done.quantise_ms());
      total.push_back(v.done.total_ms());
      double r = 0;
      for (const auto& e : v.stages) r += e.reconstruction_ms;
      recon.push_back(r);
    }
    const auto median = [](std::vector<double> x) {
      std::sort(x.begin(), x.end());
      return x[x.size() / 2];
    };
    std::printf("# server compute per view (median of %d, unshaped loopback)\n", views);
    std::printf("slice_ms,fwd_ms,quantise_ms,server_total_ms,client_reconstruction_all_stages_ms,over_c2r\n");
    std::printf("%.2f,%.2f,%.2f,%.2f,%.2f,%.2f\n", median(slice), median(fwd), median(quant), median(total),
                median(recon), median(recon) / c2r);
  }

  {
    StreamServer server(registry, bench::quiet_server_options());
    server.start();
    const size_t base = current_rss_bytes();
    std::vector<std::unique_ptr<StreamClient>> clients;
    for (int i = 0; i < 16; ++i) {
      StreamClientOptions co;
      co.port = server.port();
      clients.push_back(std::make_unique<StreamClient>(co));
      clients.back()->connect();
      clients.back()->open_dataset("phantom");
    }
    const size_t connected = current_rss_bytes();
    // Every client requests a view; the frames are decoded, not reconstructed.
    for (auto& c : clients) c->request_view(p);
    size_t peak = connected;
    for (auto& c : clients) {
      for (;;) {
        auto m = c->read_message(std::chrono::milliseconds(30000));
        require(m.has_value(), "timeout");
        peak = std::max(peak, current_rss_bytes());
        if (m->has_view_done()) break;
      }
    }
    const size_t after = current_rss_bytes();
    std::printf("# process VmRSS (MiB): server started with the dataset; 16 clients connected; peak while "
                "16 views streamed; after\n");
    std::printf("rss_base_mib,rss_16_connected_mib,rss_16_streaming_peak_mib,rss_after_mib,spectrum_mib\n");
    std::printf("%.1f,%.1f,%.1f,%.1f,%.1f\n", base / 1048576.0, connected / 1048576.0, peak / 1048576.0,
                after / 1048576.0, registry->bytes_held() / 1048576.0);
    clients.clear();
    server.stop();
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-link-bench", run, argc, argv); }
