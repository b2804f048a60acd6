// fwvr-render: the offline renderer. Parses options into RenderOptions, runs
// render_offline (render/offline_render.h) and writes the images. Exit codes:
// 0 success, 2 bad input (flags, files), 1 anything else.

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>

#include "common/cli.h"
#include "common/error.h"
#include "common/image_io.h"
#include "common/log.h"
#include "server/memory.h"
#include "common/parallel.h"
#include "render/offline_render.h"

namespace {

using namespace fwvr;

void print_help() {
  std::cout <<
R"(fwvr-render: X-ray image of a volume by Fourier(-wavelet) volume rendering.

Input (exactly one):
  --volume PATH          .nrrd .nhdr .nii .nii.gz .mha .mhd, a folder with one DICOM
                         series, or raw with --raw-dims
  --raw-dims NXxNYxNZ    headerless file: dimensions, e.g. 256x256x113
  --raw-type T           uint8 | int16 | uint16 | float32 (default uint8)
  --raw-endian E         little | big (default little)
  --raw-spacing SX,SY,SZ voxel spacing (default 1,1,1)
  --raw-header BYTES     bytes to skip before the data (default 0)
  --phantom N            built-in Kak-Slaney head phantom voxelised at N^3
  --hu MODE              CT numbers to attenuation mu = 0.02/mm (1 + HU/1000), air
                         clamped to 0: auto (default: a DICOM CT series), on, off
  --kak-slaney           phantom with the original Kak-Slaney densities
                         (default: the high-contrast set)
View:
  --direction X,Y,Z      viewing direction in patient coordinates (LPS: +x left,
                         +y posterior, +z superior; default 0,1,0: from the front)
  --up X,Y,Z             up vector (default 0,0,1: superior up)
  --size M               image size in pixels, even (default: largest volume
                         dimension, rounded up to a multiple of 2^max(J,1))
  --pixel S              pixel size in world units (default: fit)
  --fit                  fit the volume's largest extent in the image (default))
Method:
  --pad F                zero padding fraction per axis, >= 0 (default 0.2)
  --interp K             interpolation kernel (default )" << kDefaultKernelName << R"(, the paper's: cubic): )" << join_names(kernel_names()) << R"(
                         append +pre / -pre to switch spatial premultiplication
  --storage S            spectrum storage (default float): )" << join_names(storage_names()) << R"(
  --wavelet W            wavelet (default cdf97 coded, haar raw): )" << join_names(wavelet_names()) << R"(
  --levels J             Fourier-wavelet levels, 0 = plain FVR (default 0)
  --coding C             J >= 1: coded (default; embedded bit-plane stream,
                         docs/coding.md) or raw (int16 bands, the paper's)
  --budget BYTES         coded: stop the stream after BYTES bytes
  --target-psnr DB       coded: stop at this estimated PSNR (dB)
  --final-psnr DB        coded: finest quantisation, as a PSNR (default 80)
  --stages               also write the level-J approximation and every refined
                         stage, as <stem>_stage<k><ext> (coded: the first packet,
                         then doubling byte prefixes)
  --analytic             phantom only: write the exact analytic projection
  --threads T            worker threads (default: all cores)
  --measure              FFTW_MEASURE planning (slower start, faster FFT)
Output:
  --output PATH, -o PATH .exr (float), .pfm (float, bottom row first), .png (16-bit, auto window)
  --transmission         write exp(-p), the X-ray transmission, instead of the line
                         integral p (plastimatch drr -e)
  --window W --level L   PNG grey window: L - W/2 black, L + W/2 white (default: min..max)
  --log-level L          progress on stderr: trace | debug | info | warn | error | off
                         (default info: each preprocessing step as it starts)
  --help                 this text
)";
}

RawVolumeSpec parse_raw(const ArgParser& args) {
  RawVolumeSpec spec;
  const std::string dims = *args.text("raw-dims");
  int d[3];
  char x1 = 0, x2 = 0;
  std::istringstream in(dims);
  require(static_cast<bool>(in >> d[0] >> x1 >> d[1] >> x2 >> d[2]) && x1 == 'x' && x2 == 'x' &&
              in.peek() == EOF,
          "--raw-dims: expected NXxNYxNZ, got '" + dims + "'");
  spec.dims = {d[0], d[1], d[2]};
  spec.type = args.text("raw-type", "uint8");
  const std::string endian = args.text("raw-endian", "little");
  require(endian == "little" || endian == "big", "--raw-endian must be little or big");
  spec.big_endian = endian == "big";
  if (auto s = args.text("raw-spacing")) {
    const Vec3 v = parse_vec3(*s, "--raw-spacing");
    spec.spacing = {v.x, v.y, v.z};
  }
  spec.header_bytes = static_cast<size_t>(args.integer("raw-header", 0, 0, 1 << 30));
  return spec;
}

std::string stage_path(const std::string& out, size_t stage) {
  const auto slash = out.find_last_of('/');
  auto dot = out.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) dot = out.size();
  if (out.compare(dot, std::string::npos, ".gz") == 0) dot = out.find_last_of('.', dot - 1);
  return out.substr(0, dot) + "_stage" + std::to_string(stage) + out.substr(dot);
}

int run(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress lines appear as they happen, also in a pipe
  // "-o" is the one short option: rewrite it before parsing.
  std::vector<std::string> storage(argv, argv + argc);
  for (auto& a : storage)
    if (a == "-o") a = "--output";
  std::vector<const char*> av;
  for (auto& a : storage) av.push_back(a.c_str());
  ArgParser args(static_cast<int>(av.size()), av.data(),
                 {"help", "stages", "analytic", "kak-slaney", "measure", "fit", "transmission"});
  if (args.has("help")) {
    print_help();
    return 0;
  }

  RenderOptions o;
  o.volume_path = args.text("volume", "");
  o.raw = args.has("raw-dims");
  if (o.raw) o.raw_spec = parse_raw(args);
  require(o.raw || (!args.has("raw-type") && !args.has("raw-endian") && !args.has("raw-spacing") &&
                    !args.has("raw-header")),
          "--raw-type/--raw-endian/--raw-spacing/--raw-header need --raw-dims");
  o.phantom_size = args.integer("phantom", 0, 8, 1024);
  o.hu = parse_hu_mode(args.text("hu", "auto"));
  const bool transmission = args.has("transmission");
  const bool windowed = args.has("window") || args.has("level");
  const double window = args.number("window", 1, 1e-30, 1e30);
  const double level = args.number("level", 0, -1e30, 1e30);
  require(args.has("window") == args.has("level"), "--window and --level go together");
  if (args.has("kak-slaney")) o.densities = PhantomDensities::kKakSlaney;
  if (auto d = args.text("direction")) o.direction = parse_vec3(*d, "--direction");
  if (auto u = args.text("up")) o.up = parse_vec3(*u, "--up");
  o.size = args.integer("size", 0, 2, 8192);
  o.pixel = args.number("pixel", 0, 1e-9, 1e9);
  require(!(args.has("fit") && o.pixel > 0), "--fit and --pixel exclude each other");
  o.spectrum.pad = args.number("pad", 0.2, 0.0, 4.0);
  o.spectrum.kernel = parse_kernel(args.text("interp", kDefaultKernelName));
  o.spectrum.storage = parse_storage(args.text("storage", "float"));
  o.spectrum.threads = args.integer("threads", 0, 0, 256);
  o.spectrum.effort = args.has("measure") ? FftEffort::kMeasure : FftEffort::kEstimate;
  const std::string coding = args.text("coding", "coded");
  require(coding == "coded" || coding == "raw", "--coding must be coded or raw, got '" + coding + "'");
  o.coded = coding == "coded";
  o.wavelet = parse_wavelet(args.text("wavelet", o.coded ? "cdf97" : "haar"));
  o.levels = args.integer("levels", 0, 0, 12);
  o.byte_budget = static_cast<uint64_t>(args.integer("budget", 0, 0, 1 << 30));
  o.target_psnr_db = args.number("target-psnr", 0, 0, 200);
  o.final_psnr_db = args.number("final-psnr", 80, 1, 200);
  o.analytic = args.has("analytic");
  const bool stages = args.has("stages");
  const auto output = args.text("output");
  const LogLevel log_level = parse_log_level(args.text("log-level", "info"));
  args.reject_unknown();
  require(output.has_value(), "--output PATH is required (see --help)");
  require(!stages || o.levels >= 1, "--stages needs --levels J >= 1");
  require(!(o.analytic && o.levels > 0), "--analytic writes the exact projection; drop --levels");
  if (o.size) require(o.size % 2 == 0, "--size must be even, got " + std::to_string(o.size));

  // Output folders are created (a fresh clone has no out/).
  const std::filesystem::path parent = std::filesystem::path(*output).parent_path();
  if (!parent.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(parent, ec);
    require(!ec, parent.string() + ": cannot create the output folder: " + ec.message());
  }

  const auto log = make_logger("render", log_level);
  const std::string input = !o.volume_path.empty() ? o.volume_path
                            : o.phantom_size > 0   ? "phantom " + std::to_string(o.phantom_size) + "^3"
                                                   : "render";
  StepProgress progress(log, input, render_steps());
  o.progress = [&progress](const char* step) { progress.step(step); };
  RenderResult r = render_offline(o);
  progress.done();

  const auto write = [&](const std::string& path, Image image) {
    if (transmission)
      for (float& p : image.pixels) p = std::exp(-p);
    if (windowed) {
      require(path.size() >= 4 && path.compare(path.size() - 4, 4, ".png") == 0,
              "--window/--level need a .png output");
      write_image(path, image, PngWindow{static_cast<float>(level - window / 2), static_cast<float>(level + window / 2)});
    } else {
      write_image(path, image);
    }
  };
  if (stages)
    for (size_t s = 0; s < r.stages.size(); ++s) write(stage_path(*output, s), r.stages[s].image);
  write(*output, r.image);

  const auto& t = r.timings;
  std::printf("volume     %d x %d x %d, image %d x %d, pixel %g\n", r.volume_dims[0], r.volume_dims[1],
              r.volume_dims[2], r.size, r.size, r.pixel);
  std::printf("load       %9.2f ms\n", t.load_ms);
  if (!o.analytic) {
    std::printf("spectrum   %9.2f ms (pad %.2f, weight %.2f, fft %.2f, store %.2f) padded %d x %d x %d, "
                "%s %s, %.1f MiB held\n",
                t.spectrum_ms, t.spectrum_steps.pad_ms, t.spectrum_steps.weight_ms,
                t.spectrum_steps.fft_ms, t.spectrum_steps.store_ms, r.padded_dims[0],
                r.padded_dims[1], r.padded_dims[2], kernel_name(o.spectrum.kernel).c_str(),
                storage_name(o.spectrum.storage).c_str(), r.spectrum_bytes / 1048576.0);
    std::printf("slice      %9.2f ms\n", t.slice_ms);
    if (o.levels > 0) {
      std::printf("fwd        %9.2f ms (%s, J = %d)\n", t.fwd_ms, wavelet_name(o.wavelet).c_str(), o.levels);
      if (o.coded)
        std::printf("encode     %9.2f ms, decode %.2f ms (coded)\n", t.encode_ms, t.decode_ms);
      else
        std::printf("quantise   %9.2f ms\n", t.quantise_ms);
      std::printf("fwr        %9.2f ms (nonpyramidal, all stages)\n", t.reconstruct_ms);
      for (size_t s = 0; s < r.stages.size(); ++s)
        std::printf("  stage %zu  level %d, %zu bytes%s\n", s, r.stages[s].level, r.stages[s].bytes,
                    o.coded ? (", estimated " + std::to_string(r.stages[s].psnr_db) + " dB").c_str() : "");
    }
    std::printf("ifft       %9.2f ms%s\n", t.ifft_ms, o.levels > 0 ? " (all stages)" : "");
  }
  std::printf("memory     peak RSS %.1f MiB\n", peak_rss_bytes() / 1048576.0);
  std::printf("wrote      %s\n", output->c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-render", run, argc, argv); }
