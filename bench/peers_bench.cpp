// fwvr-peers-bench: the inputs and the fwvr side of the peer comparison
// (scripts/peers.sh). Never run by ctest.
//
// Writes into --out DIR: phantom.mha (the voxelised phantom, MetaImage float,
// voxel (i, j, k) at world (i - N/2, j - N/2, k - N/2) mm, the fwvr geometry
// convention), analytic.pfm (exact projection of the ellipsoids), smoothed.pfm
// (exact projection of the smoothed field the voxeliser samples), fwvr.pfm
// (FVR, J = 0, one thread) and fwvr.csv (its timings: slice extraction and
// inverse FFT per view, spectrum build once), plus view.txt with the frame
// (d, u, v, M, s) the peers must reproduce.
// Options: --phantom N (256), --size M (512), --direction X,Y,Z (1,0.35,0.2),
// --out DIR (required), --repeats K (5, timing of the per-view part),
// --interp K1,K2,... (cubic,kb6: one fwvr image and timing per kernel, as
// fwvr_<K>.pfm / fwvr_<K>.csv; pad 0.2 for all), --pixel S (N / M: the
// volume fills the image; 1 is pixel = voxel).

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "common/cli.h"
#include "common/error.h"
#include "common/image_io.h"
#include "server/phantom.h"
#include "render/offline_render.h"

namespace {

using namespace fwvr;

void write_mha(const std::string& path, const Volume& v) {
  std::ofstream f(path, std::ios::binary);
  f << "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
       "CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\n";
  f << "Offset = " << -(v.dims[0] / 2) << " " << -(v.dims[1] / 2) << " " << -(v.dims[2] / 2) << "\n";
  f << "CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 1 1 1\n";
  f << "DimSize = " << v.dims[0] << " " << v.dims[1] << " " << v.dims[2] << "\n";
  f << "ElementType = MET_FLOAT\nElementDataFile = LOCAL\n";
  f.write(reinterpret_cast<const char*>(v.data.data()), static_cast<std::streamsize>(v.data.size() * sizeof(float)));
  require(static_cast<bool>(f), path + ": write failed");
}

int run(int argc, char** argv) {
  int n = 256, m = 512, repeats = 5;
  double pixel = 0;  // 0: n / m, the whole volume across the image
  Vec3 dir{1, 0.35, 0.2};
  std::string out;
  std::vector<std::string> kernels{"cubic", "kb6"};
  CLI::App app{"fwvr-peers-bench: fwvr's images and times for the comparison with plastimatch and VTK.",
               "fwvr-peers-bench"};
  setup_app(app);
  app.add_option("--phantom", n, "Phantom size N^3")->check(CLI::Range(8, 1024));
  app.add_option("--size", m, "Image size M")->check(CLI::Range(16, 4096));
  add_vec3_option(app, "--direction", dir, "Viewing direction");
  app.add_option("--out", out, "Output folder")->type_name("DIR")->required();
  app.add_option("--repeats", repeats, "Timing repeats")->check(CLI::Range(1, 100));
  app.add_option("--pixel", pixel, "Pixel size in voxels (default N / M: the volume fills the image)")
      ->check(CLI::PositiveNumber);
  app.add_option("--interp", kernels, "Kernels, comma-separated")
      ->delimiter(',')->check(checked_by([](const std::string& t) { parse_kernel(t); }, ""));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  for (auto& k : kernels) k = kernel_name(parse_kernel(k));

  if (pixel == 0) pixel = static_cast<double>(n) / m;
  const ViewBasis b = make_view_basis(dir);
  const Volume volume = voxelise_phantom({n, n, n});
  write_mha(out + "/phantom.mha", volume);
  const auto ell = head_phantom();
  write_image(out + "/analytic.pfm", project_phantom(ell, volume.dims, b, m, pixel));
  write_image(out + "/smoothed.pfm", project_smoothed_phantom(ell, volume.dims, b, m, pixel));

  for (const std::string& kernel : kernels) {
    RenderOptions o;
    o.phantom_size = n;
    o.direction = dir;
    o.size = m;
    o.pixel = pixel;
    o.levels = 0;
    o.spectrum.threads = 1;
    o.spectrum.kernel = parse_kernel(kernel);
    const std::string stem = out + "/fwvr_" + kernel;
    FILE* csv = std::fopen((stem + ".csv").c_str(), "w");
    require(csv != nullptr, stem + ".csv: cannot write");
    std::fprintf(csv, "run,slice_ms,ifft_ms,view_ms,spectrum_ms\n");
    for (int r = 0; r < repeats; ++r) {
      const RenderResult res = render_offline(o);
      if (r == 0) write_image(stem + ".pfm", res.image);
      std::fprintf(csv, "%d,%.2f,%.2f,%.2f,%.1f\n", r, res.timings.slice_ms, res.timings.ifft_ms,
                   res.timings.slice_ms + res.timings.ifft_ms, res.timings.spectrum_ms);
    }
    std::fclose(csv);
  }
  std::ofstream view(out + "/view.txt");
  view << "d " << b.d.x << " " << b.d.y << " " << b.d.z << "\nu " << b.u.x << " " << b.u.y << " " << b.u.z
       << "\nv " << b.v.x << " " << b.v.y << " " << b.v.z << "\nsize " << m << "\npixel " << pixel << "\nphantom " << n
       << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-peers-bench", run, argc, argv); }
