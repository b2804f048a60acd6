// fwvr-server: the progressive streaming daemon (docs/protocol.md). Parses
// options (command line, optionally a --config file) into
// StreamServerOptions, builds one spectrum per dataset, runs a StreamServer
// until SIGINT/SIGTERM. Exit codes: 0 clean shutdown, 2 bad input (flags,
// files), 1 anything else.

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>

#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/log.h"
#include "server/memory.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "server/dataset_registry.h"
#include "server/health_endpoint.h"
#include "server/stream_server.h"

namespace {

using namespace fwvr;

void print_help() {
  std::cout <<
R"(fwvr-server: streams Fourier-wavelet X-ray renderings progressively (docs/protocol.md).

Datasets (default: the built-in phantom, name "phantom"):
  --volume NAME=PATH     serve the volume at PATH as NAME (repeatable); NAME is
                         [A-Za-z0-9_.-]{1,64}; clients only ever see NAME
  --phantom NAME=N       serve a phantom voxelised at N^3 as NAME (repeatable)
  --phantom-size N       size of the default phantom (default 128)
  --config FILE          key = value lines: volume = NAME=PATH, phantom = NAME=N,
                         or any long option below without "--" (e.g. port = 7000);
                         '#' starts a comment; command-line options win
Spectrum (preprocessing, once per dataset):
  --pad F                zero padding fraction (default 0.2)
  --kernel K             interpolation kernel the spectrum is built for (default )" << kDefaultKernelName << R"(): )"
            << join_names(kernel_names()) << R"(
  --storage S            spectrum storage (default float): )" << join_names(storage_names()) << R"(
  --measure              FFTW_MEASURE planning
  --fft-wisdom PATH      FFTW wisdom file, read before planning and rewritten after
  --spectrum-cache DIR   keep each spectrum as a file in DIR and map it read-only
                         (a restart or a second replica on the host maps it in
                         seconds and shares its pages); created if missing
Network:
  --bind ADDR            address to listen on (default 127.0.0.1)
  --port P               TCP port, 0 = ephemeral (default 7341); prints
                         "listening on ADDR:PORT" on stdout
  --token T              clients must send this token in their hello
  --max-sessions N       concurrent sessions (default 64)
  --max-sessions-per-address N
                         concurrent sessions from one client address (default 32;
                         0 = no limit); refused connections hold no slot
  --health-port P        plain-HTTP readiness port for load balancers and probes
                         (default -1 = none, 0 = ephemeral): "200 ready ..." once
                         every spectrum is served; prints "health on ADDR:PORT"
  --health-bind ADDR     address of the health port (default 127.0.0.1)
  --io-threads N         I/O threads (default 1)
  --workers N            compute threads (default: all cores)
  --job-threads N        threads per slice extraction (default 1)
Limits:
  --max-image-size M     largest image size (default 2048)
  --memory-budget BYTES  all sessions' send queues and views' compute buffers
                         together (default 0 = none); a view that would pass
                         it is refused with RATE_LIMITED "server memory budget"
  --max-levels J         largest J (default 8)
  --queue-cap BYTES      per-session send queue (default 8388608)
  --chunk-bytes N        band payload bytes per frame, protocol v2 (default 4096:
                         a superseding request waits <= 0.26 s at 128 kbit/s);
                         0 = whole bands
  --max-rate R           view requests per second per session (default 100)
  --burst B              request burst (default 50)
  --hello-timeout S      seconds from connect to hello (default 10)
  --idle-timeout S       seconds without reading or writing (default 300)
  --read-timeout S       seconds for one frame once it has begun (default 10)
  --first-view-timeout S seconds from hello to the first view request (default 30)
Link shaping (per connection, for benchmarks and slow-link tests):
  --link-kbps R          token bucket rate in kbit/s (0 = off)
  --link-latency-ms L    added one-way delay
  --link-burst BYTES     bucket depth (default max(1500, 2 ms of rate))
Logging (stderr, docs/operations.md):
  --log-level L          trace | debug | info | warn | error | off (default info:
                         preprocessing steps and one line per view)
  --quiet                warnings and errors only (--log-level warn); a given
                         --log-level wins
  --help
)";
}

std::vector<std::string> merged_arguments(int argc, char** argv) {
  // Configuration file values go first: ArgParser keeps the last value of an
  // option, so the command line overrides the file.
  std::vector<std::string> args{argv[0]};
  std::string config;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) config = argv[i + 1];
    if (a.rfind("--config=", 0) == 0) config = a.substr(9);
  }
  if (!config.empty()) {
    for (const auto& [key, value] : read_config_file(config)) {
      require(key != "config", config + ": a configuration file cannot include another");
      if (value == "true" || value == "on") {
        args.push_back("--" + key);
      } else {
        args.push_back("--" + key);
        args.push_back(value);
      }
    }
  }
  for (int i = 1; i < argc; ++i) args.emplace_back(argv[i]);
  return args;
}

int run(int argc, char** argv) {
  const std::vector<std::string> merged = merged_arguments(argc, argv);
  std::vector<const char*> cargs;
  for (const auto& a : merged) cargs.push_back(a.c_str());
  const ArgParser args(static_cast<int>(cargs.size()), cargs.data(), {"help", "measure", "quiet"});
  if (args.has("help")) {
    print_help();
    return 0;
  }
  (void)args.text("config");

  SpectrumOptions spectrum;
  spectrum.pad = args.number("pad", 0.2, 0.0, 4.0);
  spectrum.kernel = parse_kernel(args.text("kernel", kDefaultKernelName));
  spectrum.storage = parse_storage(args.text("storage", "float"));
  spectrum.effort = args.has("measure") ? FftEffort::kMeasure : FftEffort::kEstimate;
  spectrum.fft_wisdom = args.text("fft-wisdom", "");
  const std::string spectrum_cache = args.text("spectrum-cache", "");
  const int health_port = args.integer("health-port", -1, -1, 65535);
  const std::string health_bind = args.text("health-bind", "127.0.0.1");

  StreamServerOptions o;
  o.bind = args.text("bind", "127.0.0.1");
  o.port = static_cast<uint16_t>(args.integer("port", 7341, 0, 65535));
  o.token = args.text("token", "");
  o.max_sessions = args.integer("max-sessions", 64, 1, 100000);
  o.max_sessions_per_address = args.integer("max-sessions-per-address", 32, 0, 100000);
  o.io_threads = args.integer("io-threads", 1, 1, 64);
  o.workers = args.integer("workers", 0, 0, 256);
  o.job_threads = args.integer("job-threads", 1, 0, 256);
  o.max_image_size = args.integer("max-image-size", 2048, 2, 8192);
  o.memory_budget_bytes = static_cast<size_t>(args.number("memory-budget", 0, 0, 1e15));
  o.max_levels = args.integer("max-levels", 8, 0, 16);
  o.queue_cap_bytes = static_cast<size_t>(args.number("queue-cap", 8 << 20, 64 * 1024, 2147483648.0));
  o.chunk_bytes = static_cast<size_t>(args.integer("chunk-bytes", 4096, 0, 1 << 30));
  o.max_requests_per_second = args.number("max-rate", 100, 0.01, 1e6);
  o.request_burst = args.number("burst", 50, 1, 1e6);
  o.hello_timeout_s = args.number("hello-timeout", 10, 0.01, 86400);
  o.idle_timeout_s = args.number("idle-timeout", 300, 0.01, 86400 * 7);
  o.read_timeout_s = args.number("read-timeout", 10, 0.01, 86400);
  o.first_view_timeout_s = args.number("first-view-timeout", 30, 0.01, 86400);
  o.link.kbps = args.number("link-kbps", 0, 0, 1e8);
  o.link.latency_ms = args.number("link-latency-ms", 0, 0, 60000);
  o.link.burst_bytes = static_cast<size_t>(args.integer("link-burst", 0, 0, 1 << 30));
  o.log_level = args.has("quiet") ? LogLevel::warn : LogLevel::info;
  if (const auto level = args.text("log-level")) o.log_level = parse_log_level(*level);

  std::vector<std::pair<std::string, std::string>> volumes;
  for (const auto& v : args.all("volume")) volumes.push_back(parse_named_value(v, "--volume"));
  std::vector<std::pair<std::string, int>> phantoms;
  for (const auto& p : args.all("phantom")) {
    const auto [name, n] = parse_named_value(p, "--phantom");
    phantoms.emplace_back(name, parse_int(n, "--phantom " + name));
  }
  const int phantom_size = args.integer("phantom-size", 128, 4, 1024);
  args.reject_unknown();
  if (volumes.empty() && phantoms.empty()) phantoms.emplace_back("phantom", phantom_size);

  init_fft();
  // Every descriptor the process needs for itself (the signal pipe, the
  // io_contexts' eventfds) is opened before the port: once clients can
  // connect they may take the rest, and a descriptor opened later would fail
  // with EMFILE. A signal during preprocessing waits in the set and ends the
  // server as soon as it is ready.
  const auto log = make_logger("server", o.log_level);
  const auto spectrum_log = make_logger("spectrum", o.log_level);
  boost::asio::io_context signals_io;
  boost::asio::signal_set signals(signals_io, SIGINT, SIGTERM);
  signals.async_wait([&signals_io, &log](const boost::system::error_code&, int signal) {
    log->info("signal {}: shutting down", signal);
    signals_io.stop();  // the health port (if any) stops answering first
  });
  auto registry = std::make_shared<DatasetRegistry>();
  // The port first: "address in use" comes before minutes of preprocessing.
  // Connections that arrive meanwhile wait in the listen backlog.
  StreamServer server(registry, o);
  server.listen();
  // The health port is bound now too (its "address in use" comes at once)
  // but answers only once signals_io runs, i.e. once every spectrum is
  // served: probes that arrive meanwhile wait, and time out as "down".
  std::unique_ptr<HealthEndpoint> health;
  if (health_port >= 0) {
    health = std::make_unique<HealthEndpoint>(signals_io, health_bind, static_cast<uint16_t>(health_port), [&] {
      return std::to_string(registry->datasets().size()) + " datasets, " + std::to_string(server.session_count()) +
             " sessions";
    });
  }
  const auto progress = [&spectrum_log](const std::string& line) { spectrum_log->info("{}", line); };
  // One dataset's preprocessing, its steps logged as they start: load (read
  // or voxelise), then the spectrum build's (server/spectrum.h).
  const auto add = [&](const std::string& name, const auto& load) {
    std::vector<std::string> steps{"load"};
    steps.insert(steps.end(), std::begin(kSpectrumBuildSteps), std::end(kSpectrumBuildSteps));
    StepProgress step(spectrum_log, "dataset " + name, steps);
    step.step("load");
    const Volume volume = load();
    SpectrumOptions options = spectrum;
    options.progress = [&step](const char* s) { step.step(s); };
    registry->add(name, volume, options, progress, spectrum_cache);
    step.done();
  };
  for (const auto& [name, path] : volumes) {
    add(name, [&, &name = name, &path = path] {
      progress("dataset " + name + ": reading " + path);
      Volume volume = read_volume(path);
      if (hounsfield_to_attenuation(volume, HuMode::kAuto))
        progress("dataset " + name + ": CT numbers converted to attenuation, mu = 0.02/mm (1 + HU/1000)");
      return volume;
    });
  }
  for (const auto& [name, n] : phantoms) {
    require(n >= 4 && n <= 1024, "--phantom " + name + ": size must be in [4, 1024]");
    add(name, [&, &name = name, n = n] {
      progress("dataset " + name + ": voxelising the head phantom at " + std::to_string(n) + "^3");
      return voxelise_phantom({n, n, n});
    });
  }
  log->info("spectra hold {} MiB; process RSS {} MiB", registry->bytes_held() / (1024 * 1024),
            current_rss_bytes() / (1024 * 1024));

  server.start();
  std::printf("listening on %s\n", server.address().c_str());
  if (health) std::printf("health on %s:%u\n", health_bind.c_str(), static_cast<unsigned>(health->port()));
  std::fflush(stdout);

  signals_io.run();
  if (health) health->close();
  server.stop();
  log->info("stopped");
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-server", run, argc, argv); }
