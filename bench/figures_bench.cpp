// fwvr-figures-bench: the images behind the reproductions of the paper's
// Figs. 3/4 and 8/9 (never run by ctest). Writes into --out-dir (default "."):
//   fig3<geometry>_analytic.png, fig3<geometry>_<kernel>_pad<20|100>.png
//       head phantom, view (1, 0, 0), s = 1, FVR without premultiplication,
//       linear and cubic at 20 % and 100 % padding, in two geometries:
//         ""      128^3 -> 256 x 256, the paper's (its "doubling" of the
//                 frequency sampling: a field of view of 2N, in which the
//                 first replica of the padded volume shows near the edge and
//                 the second folds back between it and the centre, as its
//                 text describes Fig. 3(a));
//         "_n256" 256^3 -> 256 x 256 (field of view N: the replicas fold
//                 onto the object itself, at P mod N from it);
//       inverted grey (dense = dark) with one window for all, [0, max of the
//       analytic projection]. The *_ghosts.png twins use the window
//       [0, 4 % of that max], where the replicas show.
//   figures_profile<geometry>.csv
//       the column at 122/256 of the width (the paper's x = 122), every row:
//       analytic (unsmoothed ellipsoids), smoothed (the voxeliser's field),
//       and FVR for linear / cubic / linear+pre / cubic+pre at pads 0.2, 1.0.
//   fig8_haar_stage<s>.png, fig9_spline2_stage<s>.png
//       the progressive stages of render_offline (the streamed chain: FWD,
//       int16 bands, nonpyramidal FWR), J = 3, cubic at 20 % padding as in
//       the paper, in the paper's geometry (128^3 -> 256 x 256); plain grey,
//       window [0, max of the final image].
//   figures_stages.csv
//       per wavelet and stage: finest level included, payload bytes, NRMSE
//       against the final image and against the analytic projection.
// Usage: fwvr-figures-bench [--out-dir DIR] [--quick] (quick: 64^3 -> 128^2 and 128^3 -> 128^2)

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "bench/csv.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/fft.h"
#include "common/image_io.h"
#include "render/image_metrics.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "render/offline_render.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace fwvr {
namespace {

float max_of(const Image& img) { return *std::max_element(img.pixels.begin(), img.pixels.end()); }

std::string pad_tag(double pad) { return "pad" + std::to_string(static_cast<int>(pad * 100 + 0.5)); }

// Figs. 3 / 4 in one geometry: an n^3 phantom rendered to m x m.
void fig3_and_4(const std::string& out, const std::string& tag, int n, int m) {
  const Volume vol = voxelise_phantom({n, n, n});
  const auto head = head_phantom();
  const ViewBasis basis = make_view_basis({1, 0, 0});
  const Image analytic = project_phantom(head, vol.dims, basis, m, 1.0);
  const Image smoothed = project_smoothed_phantom(head, vol.dims, basis, m, 1.0);
  const PngWindow window{0.f, max_of(analytic), true};
  const PngWindow ghost_window{0.f, 0.04f * max_of(analytic), true};
  const std::string prefix = out + "/fig3" + tag + "_";
  write_image(prefix + "analytic.png", analytic, window);
  write_image(prefix + "analytic_ghosts.png", analytic, ghost_window);

  const int column = m * 122 / 256;
  std::vector<std::string> names = {"analytic", "smoothed"};
  std::vector<Image> profiles = {analytic, smoothed};
  ImageSynthesiser synth(m);
  for (double pad : {0.2, 1.0}) {
    for (const std::string kname : {"linear", "cubic", "linear+pre", "cubic+pre"}) {
      SpectrumOptions o;
      o.pad = pad;
      o.kernel = parse_kernel(kname);
      const Spectrum sp = Spectrum::build(vol, o);
      SliceRequest rq;
      rq.basis = basis;
      rq.size = m;
      rq.pixel = 1.0;
      rq.kernel = o.kernel;
      const Image img = synth.synthesise(extract_slice(sp, rq));
      if (!o.kernel.premultiply) {
        write_image(prefix + kname + "_" + pad_tag(pad) + ".png", img, window);
        write_image(prefix + kname + "_" + pad_tag(pad) + "_ghosts.png", img, ghost_window);
      }
      names.push_back(kname + "@" + std::to_string(pad).substr(0, 3));
      profiles.push_back(img);
    }
  }
  std::string header = "row,column,N,M";
  for (const std::string& name : names) header += "," + name;
  CsvFile csv(out + "/figures_profile" + tag + ".csv", header);
  for (int r = 0; r < m; ++r) {
    std::fprintf(csv.stream(), "%d,%d,%d,%d", r, column, n, m);
    for (const Image& img : profiles) std::fprintf(csv.stream(), ",%.6g", img.at(column, r));
    csv.row("");
  }
}

int run(int argc, char** argv) {
  bool quick = false;
  std::string out = ".";
  CLI::App app{"fwvr-figures-bench: the paper's figures (stages, errors) as images and CSV.", "fwvr-figures-bench"};
  setup_app(app);
  app.add_flag("--quick", quick, "Smoke run: 128^2 instead of 256^2");
  app.add_option("--out-dir", out, "Output folder")->type_name("DIR");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  init_fft();
  const int m = quick ? 128 : 256;
  fig3_and_4(out, "", m / 2, m);
  fig3_and_4(out, "_n256", m, m);
  const int n = m / 2;
  const auto head = head_phantom();
  const Image analytic = project_phantom(head, {n, n, n}, make_view_basis({1, 0, 0}), m, 1.0);

  // ---- Figs. 8 / 9
  CsvFile csv(out + "/figures_stages.csv", "wavelet,M,J,stage,level,bytes,nrmse_vs_final,nrmse_vs_analytic");
  for (const auto& [wname, fig] : {std::pair<std::string, std::string>{"haar", "fig8"}, {"spline2", "fig9"}}) {
    RenderOptions ro;
    ro.phantom_size = n;
    ro.direction = {1, 0, 0};
    ro.size = m;
    ro.pixel = 1.0;
    ro.spectrum.pad = 0.2;
    ro.spectrum.kernel = parse_kernel("cubic");
    ro.wavelet = parse_wavelet(wname);
    ro.levels = std::min(3, max_levels(ro.wavelet, m));
    const RenderResult res = render_offline(ro);
    const PngWindow stage_window{0.f, max_of(res.image), false};
    for (size_t s = 0; s < res.stages.size(); ++s) {
      const RenderStage& st = res.stages[s];
      write_image(out + "/" + fig + "_" + wname + "_stage" + std::to_string(s) + ".png", st.image, stage_window);
      csv.row("%s,%d,%d,%zu,%d,%zu,%.4e,%.4e", wname.c_str(), m, ro.levels, s, st.level, st.bytes,
              nrmse(st.image, res.image), nrmse(st.image, analytic));
    }
  }
  return 0;
}

}  // namespace
}  // namespace fwvr

int main(int argc, char** argv) { return fwvr::run_program("fwvr-figures-bench", fwvr::run, argc, argv); }
