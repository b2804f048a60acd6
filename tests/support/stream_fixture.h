#pragma once
// The loopback fixture of the integration tests (tests/integration): one
// registry with the head phantom voxelised at 32^3 (small, so a whole test
// file runs in seconds), an in-process StreamServer on 127.0.0.1 at an
// ephemeral port that collects its log lines, and the engine's direct
// picture of a view header to compare streamed images with.

#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "client/fourier_wavelet_reconstruction.h"
#include "client/stream_client.h"
#include "common/image_synthesis.h"
#include "common/log.h"
#include "common/wire.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/stream_server.h"

namespace fwvr::testing {

// Dataset "phantom": voxelise_phantom({32, 32, 32}), default spectrum, built once.
inline std::shared_ptr<const DatasetRegistry> phantom_registry() {
  static const std::shared_ptr<const DatasetRegistry> r = [] {
    init_fft();
    auto reg = std::make_shared<DatasetRegistry>();
    SpectrumOptions o;
    o.threads = 1;
    reg->add("phantom", voxelise_phantom({32, 32, 32}), o);
    return reg;
  }();
  return r;
}

// A started server on phantom_registry(): port 0, two workers unless `o`
// names a number, log lines kept in `log` (as stderr would get them); stopped (500 ms grace) at the end.
struct TestServer {
  explicit TestServer(StreamServerOptions o = {}) {
    o.port = 0;
    o.workers = o.workers ? o.workers : 2;
    o.log_sink = log;
    server = std::make_unique<StreamServer>(phantom_registry(), o);
    server->start();
  }
  ~TestServer() { server->stop(500); }
  TestServer(const TestServer&) = delete;
  TestServer& operator=(const TestServer&) = delete;

  // Options of a client of this server (10 s timeouts), with a viewport of
  // `viewport` pixels square (0: none).
  StreamClientOptions client(int viewport = 0) const { return client_at(server->port(), viewport); }
  // A client that will not read: a 4 kB receive buffer, so that the
  // server's send queue fills (the slow-consumer tests).
  StreamClientOptions sleeper_client() const {
    StreamClientOptions c = client();
    c.receive_buffer = 4096;
    return c;
  }
  // The same for another port (a proxy in front of this server).
  static StreamClientOptions client_at(uint16_t port, int viewport = 0) {
    StreamClientOptions c;
    c.port = port;
    c.viewport_width = c.viewport_height = viewport;
    c.timeout = std::chrono::seconds(10);
    return c;
  }

  // Before server: the sink outlives the server's loggers.
  std::shared_ptr<LogCapture> log = std::make_shared<LogCapture>();
  std::unique_ptr<StreamServer> server;
};

// The engine's direct path for the view a header describes: extract_slice,
// FWD, pyramidal FWR (details of levels below `finest` zeroed), one c2r.
inline Image direct_image(const v1::ViewHeader& h, int finest = 1) {
  const Dataset& d = *phantom_registry()->find(h.dataset());
  SliceRequest r;
  r.basis = {from_wire(h.d()), from_wire(h.u()), from_wire(h.v())};
  r.size = static_cast<int>(h.size());
  r.pixel = h.pixel_size();
  r.kernel = parse_kernel(h.kernel());
  const HalfSpectrum a0 = extract_slice(d.spectrum, r, 1);
  const FilterBank bank = make_filter_bank(parse_wavelet(h.wavelet()), r.size);
  WaveletBands bands = fourier_wavelet_decompose(a0, bank, static_cast<int>(h.levels()));
  for (int j = 1; j < finest; ++j) {
    for (auto& b : bands.details[j - 1]) b.fill_zero();
  }
  ImageSynthesiser synth(r.size);
  return synth.synthesise(reconstruct_pyramidal(bands, bank));
}

// A view along `d` of M = size, J = levels that fits the volume (fit), with
// `wavelet` and `coding` ("": the server's default, the coded stream on v3).
inline ViewParams fit_view(Vec3 d, int size, int levels, const std::string& wavelet = "haar",
                           const std::string& coding = "") {
  ViewParams p;
  p.coding = coding;
  p.direction = d;
  p.size = size;
  p.levels = levels;
  p.wavelet = parse_wavelet(wavelet);
  p.fit = true;
  return p;
}

}  // namespace fwvr::testing
