// fwvr-server: the progressive streaming daemon (docs/protocol.md). Parses
// options (command line, optionally a --config file) into
// StreamServerOptions, builds one spectrum per dataset, runs a StreamServer
// until SIGINT/SIGTERM. Exit codes: 0 clean shutdown, 2 bad input (flags,
// files), 1 anything else.

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/log.h"
#include "common/wire.h"
#include "server/memory.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "server/dataset_registry.h"
#include "server/health_endpoint.h"
#include "server/method_choice.h"
#include "server/stream_server.h"

namespace {

using namespace fwvr;

// Options not held by the library structs as they are typed there: dataset
// lists, kernel and storage names (parsed into SpectrumOptions afterwards),
// byte counts given as numbers (1e9 works, as before CLI11).
struct DatasetOptions {
  std::vector<std::string> volumes;   // NAME=PATH
  std::vector<std::string> phantoms;  // NAME=N
  int phantom_size = 128;
  std::string kernel = kDefaultKernelName;
  std::string storage = "float";
  double memory_budget = 0, queue_cap = double(size_t{8} << 20);
  bool measure = false, quiet = false;
  std::string log_level;                // "": info, or warn with --quiet
  std::string spectrum_cache;           // "": none
  int health_port = -1;                 // -1: none
  std::string health_bind = "127.0.0.1";
  // --tolerance: EPS (every dataset) or NAME=EPS (one), repeatable; with none,
  // kDefaultTolerance unless --kernel/--pad/--storage are given.
  std::vector<std::string> tolerances;
  double max_pad = 1.0;
  double spectrum_memory = 0;           // bytes as a number (1e9 works)
};

// A --tolerance value: EPS in (0, 1) (relative NRMSE).
double parse_tolerance(const std::string& text, const std::string& what) {
  double eps = 0;
  require(CLI::detail::lexical_cast(text, eps) && std::isfinite(eps) && eps > 0 && eps < 1, what + ": the tolerance must be in (0, 1), got '" + text + "'");
  return eps;
}

// "EPS" or "NAME=EPS": the dataset's name ("" for every dataset) and EPS.
std::pair<std::string, double> parse_tolerance_arg(const std::string& text) {
  if (text.find('=') == std::string::npos) return {"", parse_tolerance(text, "--tolerance")};
  const auto [name, eps] = parse_named_value(text, "--tolerance");
  return {name, parse_tolerance(eps, "--tolerance " + name)};
}

std::string g_text(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", x);
  return b;
}

void check_phantom(const std::string& text) {
  const auto [name, n] = parse_named_value(text, "--phantom");
  int size = 0;
  require(CLI::detail::lexical_cast(n, size) && size >= 4 && size <= 1024,
          "--phantom " + name + ": size must be an integer in [4, 1024], got '" + n + "'");
}

void add_options(CLI::App& app, DatasetOptions& d, SpectrumOptions& spectrum, StreamServerOptions& o) {
  const std::string datasets = "Datasets (default: the built-in phantom, name \"phantom\")";
  app.add_option("--volume", d.volumes,
                 "Serve the volume at PATH as NAME (repeatable); NAME is [A-Za-z0-9_.-]{1,64}; clients "
                 "only ever see NAME")
      ->type_name("NAME=PATH")
      ->default_str("")
      ->check(checked_by([](const std::string& t) { parse_named_value(t, "--volume"); }, ""))
      ->group(datasets);
  app.add_option("--phantom", d.phantoms, "Serve a phantom voxelised at N^3 as NAME (repeatable)")
      ->type_name("NAME=N")
      ->default_str("")
      ->check(checked_by(check_phantom, ""))
      ->group(datasets);
  app.add_option("--phantom-size", d.phantom_size, "Size of the default phantom")
      ->check(CLI::Range(4, 1024))
      ->group(datasets);
  app.set_config("--config", "",
                 "Read options from FILE (TOML/INI: key = value; every long option by its name without "
                 "\"--\", repeatable ones such as volume on several lines); options on the command line win")
      ->type_name("FILE")
      ->group(datasets);
  app.config_formatter(std::make_shared<ConfigFile>());
  app.allow_config_extras(CLI::config_extras_mode::error);  // a misspelt key is an error, as on the command line

  const std::string sp = "Spectrum (preprocessing, once per dataset)";
  app.add_option("--pad", spectrum.pad, "Zero padding fraction")
      ->check(kFinite)->check(CLI::Range(0.0, 4.0))->group(sp);
  app.add_option("--kernel", d.kernel,
                 "Interpolation kernel the spectrum is built for: " + join_names(kernel_names()))
      ->check(checked_by([](const std::string& t) { parse_kernel(t); }, ""))
      ->group(sp);
  app.add_option("--storage", d.storage, "Spectrum storage: " + join_names(storage_names()))
      ->check(checked_by([](const std::string& t) { parse_storage(t); }, ""))
      ->group(sp);
  app.add_option("--tolerance", d.tolerances,
                 "Accuracy per dataset, the NRMSE of the interpolation in (0, 1): the cheapest kernel, padding "
                 "and storage that meet it (docs/method.md section 6), logged per dataset; NAME=EPS for one "
                 "dataset (repeatable); --kernel/--pad/--storage fix their part, and without --tolerance "
                 "they switch the rule off")
      ->type_name("[NAME=]EPS")
      ->default_str(g_text(kDefaultTolerance) + " unless --kernel/--pad/--storage are given")
      ->check(checked_by([](const std::string& t) { parse_tolerance_arg(t); }, ""))
      ->group(sp);
  app.add_option("--max-pad", d.max_pad, "Largest padding the tolerance rule may choose")
      ->type_name("F")->check(kFinite)->check(CLI::Range(0.2, 4.0))->group(sp);
  app.add_option("--spectrum-memory", d.spectrum_memory,
                 "Bytes one dataset's spectrum may hold under the tolerance rule (0: what float storage holds at "
                 "pad 0.2); a tolerance it cannot meet is refused with the best reachable")
      ->type_name("BYTES")->check(kFinite)->check(CLI::Range(0.0, 1e15))->group(sp);
  app.add_flag("--measure", d.measure, "FFTW_MEASURE planning")->group(sp);
  app.add_option("--fft-wisdom", spectrum.fft_wisdom,
                 "FFTW wisdom file, read before planning and rewritten after")
      ->type_name("PATH")->group(sp);
  app.add_option("--spectrum-cache", d.spectrum_cache,
                 "Keep each spectrum as a file in DIR and map it read-only (a restart or a second replica on the "
                 "host maps it in seconds and shares its pages); created if missing")
      ->type_name("DIR")->group(sp);

  const std::string net = "Network";
  app.add_option("--bind", o.bind, "Address or host name to listen on")->type_name("ADDR")->group(net);
  app.add_option("--port", o.port, "TCP port, 0 = ephemeral; prints \"listening on ADDR:PORT\" on stdout")
      ->check(CLI::Range(0, 65535))->group(net);
  app.add_option("--token", o.token,
                 "Clients must send this token in their hello (needs TLS, or --allow-plaintext-token)")
      ->group(net);
  app.add_option("--tls-cert", o.tls_cert_file, "TLS: PEM certificate chain of the server (with --tls-key)")
      ->type_name("FILE")->group(net);
  app.add_option("--tls-key", o.tls_key_file, "TLS: PEM private key of --tls-cert")->type_name("FILE")->group(net);
  app.add_flag("--allow-plaintext-token", o.allow_plaintext_token,
               "Accept --token without TLS (the token then travels in clear text: trusted networks only)")
      ->group(net);
  app.add_option("--max-sessions", o.max_sessions, "Concurrent sessions")
      ->check(CLI::Range(1, 100000))->group(net);
  app.add_option("--max-sessions-per-address", o.max_sessions_per_address,
                 "Concurrent sessions from one client address (0 = no limit); refused connections hold no slot")
      ->check(CLI::Range(0, 100000))->group(net);
  app.add_option("--health-port", d.health_port,
                 "Plain-HTTP readiness port for load balancers and probes (-1 = none, 0 = ephemeral): \"200 ready "
                 "...\" once every spectrum is served; prints \"health on ADDR:PORT\"")
      ->check(CLI::Range(-1, 65535))->group(net);
  app.add_option("--health-bind", d.health_bind, "Address of the health port")->type_name("ADDR")->group(net);
  app.add_option("--io-threads", o.io_threads, "I/O threads")->check(CLI::Range(1, 64))->group(net);
  app.add_option("--workers", o.workers, "Compute threads (0: all cores)")
      ->check(CLI::Range(0, 256))->group(net);
  app.add_option("--job-threads", o.job_threads, "Threads per slice extraction")
      ->check(CLI::Range(0, 256))->group(net);

  const std::string lim = "Limits";
  app.add_option("--max-image-size", o.max_image_size, "Largest image size M")
      ->check(CLI::Range(2, 8192))->group(lim);
  app.add_option("--memory-budget", d.memory_budget,
                 "All sessions' send queues and views' compute buffers together (0 = none); a view that "
                 "would pass it is refused with RATE_LIMITED \"server memory budget\"")
      ->type_name("BYTES")->check(kFinite)->check(CLI::Range(0.0, 1e15))->group(lim);
  app.add_option("--max-levels", o.max_levels, "Largest J")->check(CLI::Range(0, 16))->group(lim);
  app.add_option("--queue-cap", d.queue_cap, "Per-session send queue")
      ->type_name("BYTES")->check(kFinite)->check(CLI::Range(64.0 * 1024, 2147483648.0))
      ->default_str(std::to_string(size_t{8} << 20))->group(lim);
  app.add_option("--chunk-bytes", o.chunk_bytes,
                 "Band payload bytes per frame, protocol v2 (4096: a superseding request waits <= 0.26 s "
                 "at 128 kbit/s); 0 = whole bands")
      ->check(CLI::Range(size_t{0}, size_t{1} << 30))->group(lim);
  app.add_option("--max-rate", o.max_requests_per_second, "View requests per second per session")
      ->check(kFinite)->check(CLI::Range(0.01, 1e6))->group(lim);
  app.add_option("--burst", o.request_burst, "Request burst")
      ->check(kFinite)->check(CLI::Range(1.0, 1e6))->group(lim);
  app.add_option("--hello-timeout", o.hello_timeout_s, "Seconds from connect to hello")
      ->check(kFinite)->check(CLI::Range(0.01, 86400.0))->group(lim);
  app.add_option("--idle-timeout", o.idle_timeout_s, "Seconds without reading or writing")
      ->check(kFinite)->check(CLI::Range(0.01, 86400.0 * 7))->group(lim);
  app.add_option("--read-timeout", o.read_timeout_s, "Seconds for one frame once it has begun")
      ->check(kFinite)->check(CLI::Range(0.01, 86400.0))->group(lim);
  app.add_option("--first-view-timeout", o.first_view_timeout_s, "Seconds from hello to the first view request")
      ->check(kFinite)->check(CLI::Range(0.01, 86400.0))->group(lim);

  const std::string link = "Link shaping (per connection, for benchmarks and slow-link tests)";
  app.add_option("--link-kbps", o.link.kbps, "Token bucket rate in kbit/s (0 = off)")
      ->check(kFinite)->check(CLI::Range(0.0, 1e8))->group(link);
  app.add_option("--link-latency-ms", o.link.latency_ms, "Added one-way delay")
      ->check(kFinite)->check(CLI::Range(0.0, 60000.0))->group(link);
  app.add_option("--link-burst", o.link.burst_bytes, "Bucket depth in bytes (0: max(1500, 2 ms of rate))")
      ->check(CLI::Range(size_t{0}, size_t{1} << 30))->group(link);
  const std::string logging = "Logging (stderr, docs/operations.md)";
  app.add_option("--log-level", d.log_level, "trace | debug | info | warn | error | off (default info)")
      ->type_name("L")->check(checked_by([](const std::string& t) { parse_log_level(t); }, ""))->group(logging);
  app.add_flag("--quiet", d.quiet, "Warnings and errors only (--log-level warn); a given --log-level wins")
      ->group(logging);
}

int run(int argc, char** argv) {
  DatasetOptions d;
  SpectrumOptions spectrum;
  StreamServerOptions o;
  o.port = kDefaultPort;
  CLI::App app{"fwvr-server: streams Fourier-wavelet X-ray renderings progressively (docs/protocol.md).",
               "fwvr-server"};
  setup_app(app);
  add_options(app, d, spectrum, o);
  if (const auto code = parse_command_line(app, argc, argv)) return *code;

  spectrum.kernel = parse_kernel(d.kernel);
  spectrum.storage = parse_storage(d.storage);
  spectrum.effort = d.measure ? FftEffort::kMeasure : FftEffort::kEstimate;
  o.memory_budget_bytes = static_cast<size_t>(d.memory_budget);
  o.queue_cap_bytes = static_cast<size_t>(d.queue_cap);
  o.log_level = d.quiet ? LogLevel::warn : LogLevel::info;
  if (!d.log_level.empty()) o.log_level = parse_log_level(d.log_level);

  MethodOptions method;
  method.kernel_fixed = app.count("--kernel") > 0;
  method.pad_fixed = app.count("--pad") > 0;
  method.storage_fixed = app.count("--storage") > 0;
  method.max_pad = d.max_pad;
  method.memory_limit = static_cast<size_t>(d.spectrum_memory);
  const bool method_given = method.kernel_fixed || method.pad_fixed || method.storage_fixed;
  double tolerance_all = method_given ? 0 : kDefaultTolerance;
  std::map<std::string, double> tolerance_of;  // NAME=EPS; the last one given wins, as for EPS
  for (const auto& t : d.tolerances) {
    const auto [name, eps] = parse_tolerance_arg(t);
    if (name.empty()) tolerance_all = eps;
    else tolerance_of[name] = eps;
  }
  const auto method_for = [&](const std::string& name) {
    MethodOptions m = method;
    const auto it = tolerance_of.find(name);
    m.tolerance = it != tolerance_of.end() ? it->second : tolerance_all;
    return m;
  };

  std::vector<std::pair<std::string, std::string>> volumes;
  for (const auto& v : d.volumes) volumes.push_back(parse_named_value(v, "--volume"));
  std::vector<std::pair<std::string, int>> phantoms;
  for (const auto& p : d.phantoms) {
    const auto [name, n] = parse_named_value(p, "--phantom");
    phantoms.emplace_back(name, std::stoi(n));  // checked by check_phantom
  }
  if (volumes.empty() && phantoms.empty()) phantoms.emplace_back("phantom", d.phantom_size);
  for (const auto& [name, eps] : tolerance_of) {
    bool known = false;
    for (const auto& v : volumes) known = known || v.first == name;
    for (const auto& p : phantoms) known = known || p.first == name;
    require(known, "--tolerance " + name + "=" + g_text(eps) + ": no dataset is called '" + name + "'");
  }
  const std::string spectrum_cache = d.spectrum_cache, health_bind = d.health_bind;
  const int health_port = d.health_port;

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
    registry->add(name, volume, options, method_for(name), progress, spectrum_cache);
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
