// fwvr-startup-bench: what a dataset costs a server at start, with and
// without the spectrum cache (server/spectrum_file.h). Never run by ctest.
//
// Per volume (the head phantom at --sizes, and the CT head when --data holds
// it), in one run, wall-clock ms of:
//   key_ms    spectrum_source_key (the hash of the voxels: paid on every
//             start with a cache);
//   build_ms  Spectrum::build, what a start without a cache costs;
//   save_ms   save_spectrum of that build into an empty cache folder;
//   map_ms    map_spectrum of the saved file with its pages in the page
//             cache (a restart, or a second replica on the host), the value
//             hash included;
//   ratio     (key_ms + map_ms) / build_ms;
//   view_equal 1 when a view through the mapped spectrum is bit-identical to
//             the built one.
// Output: CSV on stdout (or --out FILE).

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <unistd.h>
#include <vector>

#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/geometry.h"
#include "server/phantom.h"
#include "server/slice_extractor.h"
#include "server/spectrum_file.h"
#include "server/volume_io.h"

namespace {

using namespace fwvr;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

void measure(FILE* out, const std::string& name, const Volume& v, const SpectrumOptions& o, const std::string& dir) {
  auto t0 = Clock::now();
  const uint64_t key = spectrum_source_key(v, o);
  const double key_ms = ms_since(t0);
  t0 = Clock::now();
  const Spectrum built = Spectrum::build(v, o);
  const double build_ms = ms_since(t0);
  const std::string path = dir + "/" + name + ".fwspec";
  t0 = Clock::now();
  save_spectrum(built, key, path);
  const double save_ms = ms_since(t0);
  map_spectrum(path, key);  // first read: brings the file into the page cache
  t0 = Clock::now();
  const Spectrum mapped = map_spectrum(path, key);
  const double map_ms = ms_since(t0);
  const int M = 2 * v.max_dim();
  SliceRequest r{make_view_basis({1, 0.35, 0.2}), M, finest_spacing(v.spacing), built.options().kernel};
  const HalfSpectrum a = extract_slice(built, r), b = extract_slice(mapped, r);
  const bool equal = a.count() == b.count() && std::memcmp(a.data(), b.data(), a.count() * sizeof(cfloat)) == 0;
  std::fprintf(out, "%s,%d,%d,%d,%s,%.2f,%.1f,%.1f,%.2f,%.1f,%.4f,%d\n", name.c_str(), v.dims[0], v.dims[1],
               v.dims[2], storage_name(o.storage).c_str(), built.bytes_held() / 1048576.0, key_ms, build_ms, save_ms,
               map_ms, (key_ms + map_ms) / build_ms, equal ? 1 : 0);
  std::fflush(out);
  std::filesystem::remove(path);
}

int run(int argc, char** argv) {
  std::vector<int> sizes{128, 256};
  std::string data = "../shared/data", out_path, tmp_root = std::filesystem::temp_directory_path().string();
  CLI::App app{"fwvr-startup-bench: spectrum build against key + map from the spectrum cache.", "fwvr-startup-bench"};
  setup_app(app);
  app.add_option("--sizes", sizes, "Phantom sizes N, comma-separated")->delimiter(',')->check(CLI::Range(8, 1024));
  app.add_option("--data", data, "Folder with the real volumes")->type_name("DIR");
  app.add_option("--out", out_path, "CSV output (default: stdout)")->type_name("FILE");
  app.add_option("--tmp", tmp_root, "Folder for the cache files")->type_name("DIR");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  FILE* out = out_path.empty() ? stdout : std::fopen(out_path.c_str(), "w");
  require(out != nullptr, "--out: cannot write " + out_path);
  const std::string dir = tmp_root + "/fwvr_startup_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  init_fft();
  std::fprintf(out, "dataset,nx,ny,nz,storage,spectrum_mib,key_ms,build_ms,save_ms,map_ms,ratio,view_equal\n");
  SpectrumOptions o;  // the server's defaults (es6, 20 % padding)
  for (const int n : sizes) {
    const Volume v = voxelise_phantom({n, n, n});
    for (SpectrumStorage s : {SpectrumStorage::kFloat32, SpectrumStorage::kHalf}) {
      o.storage = s;
      measure(out, "phantom" + std::to_string(n), v, o, dir);
    }
  }
  const std::string ct = data + "/cthead_stanford/CThead.nhdr";
  if (std::filesystem::exists(ct)) {
    const Volume v = read_volume(ct);
    o.storage = SpectrumStorage::kFloat32;
    measure(out, "cthead", v, o, dir);
  } else {
    std::fprintf(stderr, "notice: %s missing: the CT head is left out\n", ct.c_str());
  }
  std::filesystem::remove_all(dir);
  if (out != stdout) std::fclose(out);
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-startup-bench", run, argc, argv); }
