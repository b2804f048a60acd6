// fwvr-client: headless streaming client. Connects to fwvr-server, opens a
// dataset, requests one view (or an orbit of N views about the up axis) and
// writes every refinement stage as an image plus a JSON-lines log of the
// stages. Exit codes: 0 success, 2 bad input or a server error, 1 anything else.

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <tuple>
#include <utility>

#include "client/reconnecting_client.h"
#include "client/stage_log.h"
#include "client/stream_client.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/image_io.h"
#include "common/wire.h"

namespace {

using namespace fwvr;

Vec3 rotate_about(const Vec3& v, const Vec3& axis, double angle) {
  // Rodrigues: v cos + (k x v) sin + k (k.v)(1 - cos), k = unit axis.
  const Vec3 k = (1.0 / norm(axis)) * axis;
  const double c = std::cos(angle), s = std::sin(angle);
  return c * v + s * cross(k, v) + (dot(k, v) * (1 - c)) * k;
}

// The default wavelet at image size M: cdf97, the coded stream's best
// (docs/results.md), as fwvr-render's coded default; haar where cdf97 allows
// no level at all (4 R_1 = 28 > M, common/wavelet_filters.h), so that a
// default request never fails at a small M. M = 0 (unknown): cdf97.
Wavelet default_wavelet(int size) {
  const bool fits = size <= 0 || size % 2 != 0 || max_levels(kDefaultCodedWavelet, size) >= 1;
  return fits ? kDefaultCodedWavelet : Wavelet::kHaar;
}

// What fwvr-client takes besides StreamClientOptions and ViewParams.
struct CommandLine {
  bool headless = false, list = false;
  std::string viewport;  // WxH
  int timeout_ms = 30000;
  int orbit = 1;
  int retries = 0;
  std::string prefix, format = "exr", log_path, dataset;
  std::string wavelet;  // "": default_wavelet(M)
};

std::pair<int, int> parse_viewport(const std::string& text) {
  const size_t x = text.find('x');
  int w = -1, h = -1;
  require(x != std::string::npos && CLI::detail::lexical_cast(text.substr(0, x), w) &&
              CLI::detail::lexical_cast(text.substr(x + 1), h) && w >= 0 && h >= 0,
          "expected WxH (non-negative integers), got '" + text + "'");
  return {w, h};
}

void add_options(CLI::App& app, CommandLine& c, StreamClientOptions& co, ViewParams& p) {
  app.add_flag("--headless", c.headless, "Required (the interactive viewer is a separate program)")->required();
  const std::string conn = "Connection";
  app.add_option("--host", co.host, "Server address")->group(conn);
  app.add_option("--port", co.port, "Server port")->check(CLI::Range(1, 65535))->group(conn);
  app.add_option("--token", co.token, "Access token")->group(conn);
  add_tls_client_options(app, co.tls, conn);
  app.add_option("--dataset", c.dataset, "Dataset to open (default: the first one listed)")
      ->type_name("NAME")->group(conn);
  app.add_flag("--list", c.list, "Print the server's datasets and exit")->group(conn);
  app.add_option("--viewport", c.viewport, "Viewport announced in the hello (default: no limit)")
      ->type_name("WxH")->check(checked_by([](const std::string& t) { parse_viewport(t); }, ""))
      ->group(conn);
  app.add_option("--timeout-ms", c.timeout_ms, "Per exchange")->check(CLI::Range(1, 3600000))->group(conn);
  app.add_option("--retries", c.retries,
                 "When the connection fails or the server is busy or stopping (not when it refuses the "
                 "request): connect again after 50 ms doubling to 2 s (jittered) and ask for the view again, "
                 "up to N times per view (behind a load balancer: another replica answers)")
      ->type_name("N")->check(CLI::Range(0, 1000))->group(conn);

  const std::string view = "View";
  add_vec3_option(app, "--direction", p.direction, "Viewing direction, patient LPS (0,1,0: from the front)")
      ->group(view);
  add_vec3_option(app, "--up", p.up, "Up vector")->group(view);
  app.add_option("--orbit", c.orbit, "N views, rotated about the up axis by 360/N degrees each")
      ->type_name("N")->check(CLI::Range(1, 100000))->group(view);
  app.add_option("--size", p.size, "Image size (0: the dataset's)")->type_name("M")
      ->check(CLI::Range(0, 65536))->group(view);
  auto* pixel = app.add_option("--pixel", p.pixel, "Pixel size in world units (0: the dataset's)")
                    ->type_name("S")->check(kFinite)->check(CLI::Range(0.0, 1e9))->group(view);
  app.add_flag("--fit", p.fit, "Fit the volume in the image")->excludes(pixel)->group(view);
  app.add_option("--levels", p.levels,
                 "Wavelet levels J (default: 3, or the most the wavelet allows at the size; given: exactly J)")
      ->check(CLI::Range(0, 30))->group(view);
  app.add_option("--wavelet", c.wavelet,
                 "Wavelet: " + join_names(wavelet_names()) + " (default: cdf97, or haar where cdf97 allows no level, M < 28)")
      ->check(checked_by([](const std::string& t) { parse_wavelet(t); }, ""))->group(view);
  app.add_option("--kernel", p.kernel, "Interpolation kernel (default: the dataset's)")->group(view);
  app.add_option("--tolerance", p.tolerance,
                 "NRMSE of the interpolation the view must meet, in (0, 1); the server refuses it, naming what the "
                 "dataset reaches, when its spectrum cannot (docs/method.md section 6)")
      ->type_name("EPS")->check(kFinite)->check(CLI::Range(1e-12, 0.999999))->default_str("none")->group(view);
  app.add_option("--finest-level", p.finest_level, "Finest detail level wanted (0: all)")
      ->check(CLI::Range(0, 30))->group(view);
  app.add_flag("--interacting", p.interacting, "Approximation only (raw) / a small budget (coded)")->group(view);

  const std::string coded = "Coded stream (protocol v3)";
  app.add_option("--coding", p.coding, "embedded (the v3 default: the coded stream) or raw (int16 bands)")
      ->check(CLI::IsMember({"", "raw", "embedded"}))->default_str("embedded")->group(coded);
  app.add_option("--budget", p.byte_budget, "Payload bytes to send (0: all)")->type_name("BYTES")
      ->check(CLI::Range(uint64_t{0}, uint64_t{1000000000000}))->group(coded);
  app.add_option("--target-psnr", p.target_psnr_db, "Stop at this estimated PSNR in dB (0: none)")
      ->type_name("DB")->check(kFinite)->check(CLI::Range(0.0, 200.0))->group(coded);
  app.add_option("--refresh-ms", co.refresh_ms, "At most one picture per T ms")->type_name("T")
      ->check(kFinite)->check(CLI::Range(0.0, 60000.0))->group(coded);

  const std::string out = "Output";
  app.add_option("--out-prefix", c.prefix,
                 "Stage images PATH_v<view>_s<stage>.<format>, stage 0 = the approximation (default: none)")
      ->type_name("PATH")->group(out);
  app.add_option("--format", c.format, "Stage image format")->check(CLI::IsMember({"exr", "pfm", "png"}))
      ->group(out);
  app.add_option("--log", c.log_path, "JSON lines, one per stage (default: stdout)")->type_name("FILE")
      ->group(out);
}

int run(int argc, char** argv) {
  CommandLine c;
  StreamClientOptions co;
  co.port = kDefaultPort;
  ViewParams p;
  p.direction = {0, 1, 0};
  CLI::App app{"fwvr-client --headless: stream views from fwvr-server and write every stage.", "fwvr-client"};
  setup_app(app);
  add_options(app, c, co, p);
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  co.timeout = std::chrono::milliseconds(c.timeout_ms);
  p.wavelet = c.wavelet.empty() ? default_wavelet(p.size) : parse_wavelet(c.wavelet);
  // A default request never fails for a long filter at a small M (cdf97: J <= 1 at M = 32).
  p.levels_at_most = app.count("--levels") == 0;
  if (!c.viewport.empty()) std::tie(co.viewport_width, co.viewport_height) = parse_viewport(c.viewport);
  const int orbit = c.orbit;
  const std::string prefix = c.prefix, format = c.format, log_path = c.log_path;
  std::string dataset = c.dataset;
  const bool list = c.list;

  init_fft();
  if (list) {
    StreamClient client(co);
    client.connect();
    for (const auto& d : client.list_datasets()) {
      std::printf("%s %ux%ux%u\n", d.name().c_str(), d.dims(0), d.dims(1), d.dims(2));
    }
    return 0;
  }
  // One connection (any failure ends the program), or with --retries a
  // ReconnectingClient, which makes the first connection too.
  std::unique_ptr<StreamClient> client;
  std::unique_ptr<ReconnectingClient> reconnecting;
  if (c.retries > 0) {
    RetryPolicy policy;
    policy.attempts = c.retries + 1;
    reconnecting = std::make_unique<ReconnectingClient>(co, dataset, policy);
  } else {
    client = std::make_unique<StreamClient>(co);
    client->connect();
    if (dataset.empty()) {
      const auto datasets = client->list_datasets();
      require(!datasets.empty(), "the server serves no datasets");
      dataset = datasets.front().name();
    }
    const v1::DatasetInfo info = client->open_dataset(dataset);
    if (c.wavelet.empty() && p.size == 0) p.wavelet = default_wavelet(static_cast<int>(info.default_image_size()));
  }

  std::ofstream log_file;
  if (!log_path.empty()) {
    log_file.open(log_path);
    require(static_cast<bool>(log_file), log_path + ": cannot write the log");
  }
  std::ostream& log = log_path.empty() ? std::cout : log_file;

  const Vec3 start = p.direction;
  for (int view = 0; view < orbit; ++view) {
    ViewParams vp = p;
    vp.direction = rotate_about(start, p.up, 2 * M_PI * view / orbit);
    const auto on_stage = [&](const StageEvent& e) {
      std::string path;
      if (!prefix.empty()) {
        path = prefix + "_v" + std::to_string(view) + "_s" + std::to_string(e.stage) + "." + format;
        write_image(path, *e.image);
      }
      log << stage_log_line(view, e, path) << "\n" << std::flush;
    };
    const ViewSummary s = reconnecting ? reconnecting->render(vp, on_stage) : client->render(vp, on_stage);
    if (reconnecting) dataset = reconnecting->dataset();
    std::fprintf(stderr,
                 "view %d: %s M=%u J=%u kernel %s (predicted error %.2g) %zu stages, %llu bytes, %.1f ms "
                 "(server: slice %.1f, fwd %.1f, quantise %.1f, total %.1f ms)\n",
                 view, dataset.c_str(), s.header.size(), s.header.levels(), s.header.kernel().c_str(),
                 s.header.predicted_error(), s.stages.size(),
                 static_cast<unsigned long long>(s.bytes_received), s.ms_total, s.done.slice_ms(), s.done.fwd_ms(),
                 s.done.quantise_ms(), s.done.total_ms());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-client", run, argc, argv); }
