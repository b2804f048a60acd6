// fwvr-client: headless streaming client. Connects to fwvr-server, opens a
// dataset, requests one view (or an orbit of N views about the up axis) and
// writes every refinement stage as an image plus a JSON-lines log of the
// stages. Exit codes: 0 success, 2 bad input or a server error, 1 anything else.

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include "client/stream_client.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/image_io.h"

namespace {

using namespace fwvr;

void print_help() {
  std::cout <<
R"(fwvr-client --headless: stream views from fwvr-server and write every stage.

  --headless             required (the interactive viewer is a separate program)
  --host H               server address (default 127.0.0.1)
  --port P               server port (default 7341)
  --token T              access token
  --dataset NAME         dataset to open (default: the first one listed)
  --list                 print the server's datasets and exit
  --direction X,Y,Z      viewing direction, patient LPS (default 0,1,0: from the front)
  --up X,Y,Z             up vector (default 0,0,1)
  --orbit N              N views, rotated about the up axis by 360/N degrees each
  --size M               image size (default: the dataset's)
  --pixel S | --fit      pixel size in world units, or fit the volume in the image
  --levels J             wavelet levels (default 3)
  --wavelet W            haar, spline2, cdf97 (default haar)
  --kernel K             interpolation kernel (default: the dataset's)
  --viewport WxH         viewport announced in the hello (default: no limit)
  --finest-level J       finest detail level wanted (default: all)
  --interacting          approximation only (raw) / a small budget (coded)
  --coding C             embedded (the v3 default: the coded stream) or raw (int16 bands)
  --budget BYTES         coded: payload bytes to send (default: all)
  --target-psnr DB       coded: stop at this estimated PSNR (default: none)
  --refresh-ms T         coded: at most one picture per T ms (default 40)
  --out-prefix PATH      stage images PATH_v<view>_s<stage>.<format> (default: none written)
  --format F             exr | pfm | png (default exr)
  --log FILE             JSON lines: one per stage (default: stdout)
  --timeout-ms T         per exchange (default 30000)
)";
}

Vec3 rotate_about(const Vec3& v, const Vec3& axis, double angle) {
  // Rodrigues: v cos + (k x v) sin + k (k.v)(1 - cos), k = unit axis.
  const Vec3 k = (1.0 / norm(axis)) * axis;
  const double c = std::cos(angle), s = std::sin(angle);
  return c * v + s * cross(k, v) + (dot(k, v) * (1 - c)) * k;
}

int run(int argc, char** argv) {
  const ArgParser args(argc, argv, {"help", "headless", "list", "fit", "interacting"});
  if (args.has("help")) {
    print_help();
    return 0;
  }
  require(args.has("headless"), "only --headless mode is available in fwvr-client (see --help)");
  StreamClientOptions co;
  co.host = args.text("host", "127.0.0.1");
  co.port = static_cast<uint16_t>(args.integer("port", 7341, 1, 65535));
  co.token = args.text("token", "");
  co.timeout = std::chrono::milliseconds(args.integer("timeout-ms", 30000, 1, 3600000));
  if (auto vp = args.text("viewport")) {
    const size_t x = vp->find('x');
    require(x != std::string::npos, "--viewport: expected WxH, got '" + *vp + "'");
    co.viewport_width = parse_int(vp->substr(0, x), "--viewport width");
    co.viewport_height = parse_int(vp->substr(x + 1), "--viewport height");
    require(co.viewport_width >= 0 && co.viewport_height >= 0, "--viewport must be non-negative");
  }
  ViewParams p;
  p.direction = parse_vec3(args.text("direction", "0,1,0"), "--direction");
  p.up = parse_vec3(args.text("up", "0,0,1"), "--up");
  p.size = args.integer("size", 0, 0, 65536);
  p.pixel = args.number("pixel", 0, 0, 1e9);
  p.fit = args.has("fit");
  p.levels = args.integer("levels", 3, 0, 30);
  p.wavelet = parse_wavelet(args.text("wavelet", wavelet_name(kDefaultWavelet)));
  p.kernel = args.text("kernel", "");
  p.finest_level = args.integer("finest-level", 0, 0, 30);
  p.interacting = args.has("interacting");
  p.coding = args.text("coding", "");
  require(p.coding.empty() || p.coding == "raw" || p.coding == "embedded", "--coding must be raw or embedded");
  p.byte_budget = static_cast<uint64_t>(args.number("budget", 0, 0, 1e12));
  p.target_psnr_db = args.number("target-psnr", 0, 0, 200);
  co.refresh_ms = args.number("refresh-ms", 40, 0, 60000);
  const int orbit = args.integer("orbit", 1, 1, 100000);
  const std::string prefix = args.text("out-prefix", "");
  const std::string format = args.text("format", "exr");
  require(format == "exr" || format == "pfm" || format == "png", "--format must be exr, pfm or png");
  const std::string log_path = args.text("log", "");
  std::string dataset = args.text("dataset", "");
  const bool list = args.has("list");
  args.reject_unknown();

  init_fft();
  StreamClient client(co);
  client.connect();
  const auto datasets = client.list_datasets();
  if (list) {
    for (const auto& d : datasets) {
      std::printf("%s %ux%ux%u\n", d.name().c_str(), d.dims(0), d.dims(1), d.dims(2));
    }
    return 0;
  }
  if (dataset.empty()) {
    require(!datasets.empty(), "the server serves no datasets");
    dataset = datasets.front().name();
  }
  const v1::DatasetInfo info = client.open_dataset(dataset);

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
      char line[512];
      std::snprintf(line, sizeof line,
                    "{\"view\":%d,\"request_id\":%llu,\"stage\":%d,\"level\":%d,\"bytes\":%llu,"
                    "\"ms_since_request\":%.3f,\"reconstruction_ms\":%.3f,\"c2r_ms\":%.3f,\"last\":%s,"
                    "\"coded\":%s,\"stream_bytes\":%llu,\"psnr_db\":%.2f,\"packets\":%d,\"image\":\"%s\"}",
                    view, static_cast<unsigned long long>(e.request_id), e.stage, e.level,
                    static_cast<unsigned long long>(e.bytes_received), e.ms_since_request, e.reconstruction_ms,
                    e.c2r_ms, e.last ? "true" : "false", e.coded ? "true" : "false",
                    static_cast<unsigned long long>(e.stream_bytes), e.psnr_db, e.packets, path.c_str());
      log << line << "\n" << std::flush;
    };
    const ViewSummary s = client.render(vp, on_stage);
    std::fprintf(stderr,
                 "view %d: %s M=%u J=%u %zu stages, %llu bytes, %.1f ms (server: slice %.1f, fwd %.1f, "
                 "quantise %.1f, total %.1f ms)\n",
                 view, info.name().c_str(), s.header.size(), s.header.levels(), s.stages.size(),
                 static_cast<unsigned long long>(s.bytes_received), s.ms_total, s.done.slice_ms(), s.done.fwd_ms(),
                 s.done.quantise_ms(), s.done.total_ms());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-client", run, argc, argv); }
