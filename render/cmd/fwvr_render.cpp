// fwvr-render: the offline renderer. Parses options into RenderOptions, runs
// render_offline (render/offline_render.h) and writes the images. Exit codes:
// 0 success, 2 bad input (flags, files), 1 anything else.

#include <array>
#include <cmath>
#include <optional>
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

// What fwvr-render takes besides RenderOptions, and the option texts that
// RenderOptions holds parsed (kernel, storage, wavelet, HU mode).
struct CommandLine {
  std::string raw_dims, raw_endian = "little";
  Vec3 raw_spacing{1, 1, 1};
  std::string hu = "auto", kernel = kDefaultKernelName, storage = "float", wavelet, coding = "coded";
  bool kak_slaney = false, fit = false, measure = false, stages = false, transmission = false;
  double window = 1, level = 0;
  std::string output, log_level = "info";
  // --tolerance: applies when given, or by default (kDefaultTolerance) when
  // none of --interp, --pad, --storage is given (run() decides).
  double tolerance = kDefaultTolerance;
  double spectrum_memory = 0;  // bytes as a number (1e9 works)
};

// %g of a number, for --help defaults.
std::string g_text(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", x);
  return b;
}

void check_raw_dims(const std::string& dims) {
  int d[3];
  char x1 = 0, x2 = 0;
  std::istringstream in(dims);
  require(static_cast<bool>(in >> d[0] >> x1 >> d[1] >> x2 >> d[2]) && x1 == 'x' && x2 == 'x' &&
              in.peek() == EOF,
          "expected NXxNYxNZ, got '" + dims + "'");
}

std::array<int, 3> parse_raw_dims(const std::string& dims) {
  std::array<int, 3> d{};
  char x = 0;
  std::istringstream in(dims);
  in >> d[0] >> x >> d[1] >> x >> d[2];  // checked by check_raw_dims
  return d;
}

void add_options(CLI::App& app, CommandLine& c, RenderOptions& o) {
  const std::string in = "Input (exactly one of --volume and --phantom)";
  app.add_option("--volume", o.volume_path,
                 ".nrrd .nhdr .nii .nii.gz .mha .mhd, a folder with one DICOM series, or raw with --raw-dims")
      ->type_name("PATH")->group(in);
  auto* raw = app.add_option("--raw-dims", c.raw_dims, "Headerless file: dimensions, e.g. 256x256x113")
                  ->type_name("NXxNYxNZ")->check(checked_by(check_raw_dims, ""))->group(in);
  app.add_option("--raw-type", o.raw_spec.type, "Voxel type")
      ->default_str("uint8")->check(CLI::IsMember({"uint8", "int16", "uint16", "float32"}))
      ->needs(raw)->group(in);
  app.add_option("--raw-endian", c.raw_endian, "Byte order")
      ->check(CLI::IsMember({"little", "big"}))->needs(raw)->group(in);
  add_vec3_option(app, "--raw-spacing", c.raw_spacing, "Voxel spacing")->needs(raw)->group(in);
  app.add_option("--raw-header", o.raw_spec.header_bytes, "Bytes to skip before the data")
      ->check(CLI::Range(size_t{0}, size_t{1} << 30))->needs(raw)->group(in);
  app.add_option("--phantom", o.phantom_size, "Built-in Kak-Slaney head phantom voxelised at N^3")
      ->type_name("N")->check(CLI::Range(8, 1024))->default_str("")->group(in);
  app.add_option("--hu", c.hu,
                 "CT numbers to attenuation mu = 0.02/mm (1 + HU/1000), air clamped to 0: auto (a DICOM CT "
                 "series), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}))->group(in);
  app.add_flag("--kak-slaney", c.kak_slaney,
               "Phantom with the original Kak-Slaney densities (default: the high-contrast set)")
      ->group(in);

  const std::string view = "View";
  add_vec3_option(app, "--direction", o.direction,
                  "Viewing direction in patient coordinates (LPS: +x left, +y posterior, +z superior; "
                  "0,1,0: from the front)")
      ->group(view);
  add_vec3_option(app, "--up", o.up, "Up vector (0,0,1: superior up)")->group(view);
  app.add_option("--size", o.size,
                 "Image size in pixels, even (default: largest volume dimension, rounded up to a multiple "
                 "of 2^max(J,1))")
      ->type_name("M")->check(CLI::Range(2, 8192))->default_str("")->group(view);
  auto* pixel = app.add_option("--pixel", o.pixel, "Pixel size in world units (default: fit)")
                    ->type_name("S")->check(kFinite)->check(CLI::Range(1e-9, 1e9))->default_str("")
                    ->group(view);
  app.add_flag("--fit", c.fit, "Fit the volume's largest extent in the image (the default)")
      ->excludes(pixel)->group(view);

  const std::string method = "Method";
  app.add_option("--tolerance", c.tolerance,
                 "Accuracy wanted, the NRMSE of the interpolation in (0, 1): picks kernel, width, padding and "
                 "storage, the cheapest that meets it (docs/method.md section 6); --interp/--pad/--storage fix "
                 "their part, and without --tolerance they switch the rule off")
      ->type_name("EPS")->check(kFinite)->check(CLI::Range(1e-12, 0.999999))
      ->default_str(g_text(kDefaultTolerance) + " unless --interp/--pad/--storage are given")->group(method);
  app.add_option("--max-pad", o.method.max_pad, "Largest padding the tolerance rule may choose")
      ->type_name("F")->check(kFinite)->check(CLI::Range(0.2, 4.0))->group(method);
  app.add_option("--spectrum-memory", c.spectrum_memory,
                 "Bytes the spectrum may hold under the tolerance rule (0: what float storage holds at pad "
                 "0.2); a tolerance it cannot meet is refused with the best reachable")
      ->type_name("BYTES")->check(kFinite)->check(CLI::Range(0.0, 1e15))->group(method);
  app.add_option("--pad", o.spectrum.pad, "Zero padding fraction per axis")
      ->check(kFinite)->check(CLI::Range(0.0, 4.0))->group(method);
  app.add_option("--interp", c.kernel,
                 "Interpolation kernel (the paper's: cubic): " + join_names(kernel_names()) +
                     "; append +pre / -pre to switch spatial premultiplication")
      ->check(checked_by([](const std::string& t) { parse_kernel(t); }, ""))->group(method);
  app.add_option("--storage", c.storage, "Spectrum storage: " + join_names(storage_names()))
      ->check(checked_by([](const std::string& t) { parse_storage(t); }, ""))->group(method);
  app.add_option("--wavelet", c.wavelet, "Wavelet: " + join_names(wavelet_names()))
      ->default_str("cdf97 coded, haar raw")
      ->check(checked_by([](const std::string& t) { parse_wavelet(t); }, ""))->group(method);
  app.add_option("--levels", o.levels, "Fourier-wavelet levels J, 0 = plain FVR")
      ->check(CLI::Range(0, 12))->group(method);
  app.add_option("--coding", c.coding,
                 "J >= 1: coded (embedded bit-plane stream, docs/coding.md) or raw (int16 bands, the paper's)")
      ->check(CLI::IsMember({"coded", "raw"}))->group(method);
  app.add_option("--budget", o.byte_budget, "Coded: stop the stream after BYTES bytes (0: none)")
      ->type_name("BYTES")->check(CLI::Range(uint64_t{0}, uint64_t{1} << 30))->group(method);
  app.add_option("--target-psnr", o.target_psnr_db, "Coded: stop at this estimated PSNR in dB (0: none)")
      ->type_name("DB")->check(kFinite)->check(CLI::Range(0.0, 200.0))->group(method);
  app.add_option("--final-psnr", o.final_psnr_db, "Coded: finest quantisation, as a PSNR in dB")
      ->type_name("DB")->check(kFinite)->check(CLI::Range(1.0, 200.0))->group(method);
  app.add_flag("--stages", c.stages,
               "Also write stage k = 0 (the level-J approximation), 1, ... (each refinement) as "
               "<stem>_stage<k><ext> (coded: the first packet, then doubling byte prefixes)")
      ->group(method);
  app.add_flag("--analytic", o.analytic, "Phantom only: write the exact analytic projection")->group(method);
  app.add_option("--threads", o.spectrum.threads, "Worker threads (0: all cores)")
      ->check(CLI::Range(0, 256))->group(method);
  app.add_flag("--measure", c.measure, "FFTW_MEASURE planning (slower start, faster FFT)")->group(method);

  const std::string out = "Output";
  app.add_option("-o,--output", c.output,
                          ".exr (float), .pfm (float, bottom row first), .png (16-bit, auto window)")
               ->type_name("PATH")->required()->group(out);
  app.add_flag("--transmission", c.transmission,
               "Write exp(-p), the X-ray transmission, instead of the line integral p (plastimatch drr -e)")
      ->group(out);
  auto* window = app.add_option("--window", c.window, "PNG grey window: L - W/2 black, L + W/2 white "
                                                      "(default: min..max)")
                     ->type_name("W")->check(kFinite)->check(CLI::Range(1e-30, 1e30))->default_str("")
                     ->group(out);
  auto* level = app.add_option("--level", c.level, "PNG grey level L (with --window)")
                    ->type_name("L")->check(kFinite)->default_str("")->group(out);
  window->needs(level);
  level->needs(window);
  app.add_option("--log-level", c.log_level, "Progress on stderr: trace | debug | info | warn | error | off")
      ->type_name("L")->check(checked_by([](const std::string& t) { parse_log_level(t); }, ""))->group(out);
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
  CommandLine c;
  RenderOptions o;
  o.raw_spec.type = "uint8";
  CLI::App app{"fwvr-render: X-ray image of a volume by Fourier(-wavelet) volume rendering.", "fwvr-render"};
  setup_app(app);
  add_options(app, c, o);
  if (const auto code = parse_command_line(app, argc, argv)) return *code;

  o.raw = !c.raw_dims.empty();
  if (o.raw) {
    o.raw_spec.dims = parse_raw_dims(c.raw_dims);
    o.raw_spec.big_endian = c.raw_endian == "big";
    o.raw_spec.spacing = {c.raw_spacing.x, c.raw_spacing.y, c.raw_spacing.z};
  }
  o.hu = parse_hu_mode(c.hu);
  if (c.kak_slaney) o.densities = PhantomDensities::kKakSlaney;
  o.spectrum.kernel = parse_kernel(c.kernel);
  o.spectrum.storage = parse_storage(c.storage);
  o.method.kernel_fixed = app.count("--interp") > 0;
  o.method.pad_fixed = app.count("--pad") > 0;
  o.method.storage_fixed = app.count("--storage") > 0;
  const bool method_given = o.method.kernel_fixed || o.method.pad_fixed || o.method.storage_fixed;
  o.method.tolerance = app.count("--tolerance") > 0 ? c.tolerance : method_given ? 0 : kDefaultTolerance;
  o.method.memory_limit = static_cast<size_t>(c.spectrum_memory);
  o.spectrum.effort = c.measure ? FftEffort::kMeasure : FftEffort::kEstimate;
  o.coded = c.coding == "coded";
  o.wavelet = !c.wavelet.empty() ? parse_wavelet(c.wavelet) : o.coded ? kDefaultCodedWavelet : kDefaultWavelet;
  const bool transmission = c.transmission, stages = c.stages;
  const bool windowed = app.count("--window") > 0;
  const double window = c.window, level = c.level;
  const std::optional<std::string> output = c.output;
  const LogLevel log_level = parse_log_level(c.log_level);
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
  StepProgress progress(log, input, render_steps(o.analytic));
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
                r.padded_dims[1], r.padded_dims[2], kernel_name(r.method.kernel).c_str(),
                storage_name(r.method.storage).c_str(), r.spectrum_bytes / 1048576.0);
    if (o.method.tolerance > 0)
      std::printf("method     %s (tolerance %g)\n", describe(r.method).c_str(), o.method.tolerance);
    else
      std::printf("method     %s (as given)\n", describe(r.method).c_str());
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
