// fwvr-render as a user runs it: bad flags and values exit with code 2 and a
// message naming the problem; good runs write images that read back.

#include <catch2/catch.hpp>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

#include "common/image_io.h"
#include "render/image_metrics.h"
#include "tests/support/program_run.h"

namespace {

using Run = fwvr::testing::ProgramRun;
using fwvr::testing::run_render;

std::string temp_path(const std::string& name) { return fwvr::testing::temp_path("fwvr_render_test", name); }

}  // namespace

TEST_CASE("fwvr-render rejects bad flags and values with a clear message", "[cmd]") {
  const std::string out = " -o " + temp_path("bad.exr");
  struct Case {
    const char* args;
    const char* message;  // a fragment the message must contain
  };
  const Case cases[] = {
      {"--phantom 16 --direction 0,0,0", "direction"},
      {"--phantom 16 --direction nan,0,1", "direction"},
      {"--phantom 16 --direction 1,2", "direction"},
      {"--phantom 16 --pad -0.5", "--pad"},
      {"--phantom 16 --pad abc", "--pad"},
      {"--phantom 16 --size 0", "--size"},
      {"--phantom 16 --size 31", "even"},
      {"--phantom 16 --pixel 0", "--pixel"},
      {"--phantom 16 --interp sinc9", "kernel"},
      {"--phantom 16 --storage int8", "storage"},
      {"--phantom 16 --wavelet db4", "wavelet"},
      {"--phantom 32 --wavelet spline2 --levels 3", "level"},  // 32 / 2^2 = 8 < 41 taps
      {"--phantom 16 --levels 40", "levels"},
      {"--phantom 16 --frobnicate 3", "not expected: --frobnicate 3"},  // CLI11: an unknown option
      {"--phantom 16 --log-level loud", "trace|debug|info|warn|error|off"},
      {"--phantom 16 --stages", "--stages"},
      {"--volume /nonexistent/file.nrrd", "/nonexistent/file.nrrd"},
      {"--volume a.nrrd --phantom 16", "exactly one"},
      {"", "exactly one"},
  };
  for (const Case& c : cases) {
    INFO(c.args);
    const Run r = run_render(std::string(c.args) + out);
    INFO(r.output);
    CHECK(r.status == 2);
    CHECK(r.output.find(c.message) != std::string::npos);
  }
  // Missing output and an unwritable extension.
  CHECK(run_render("--phantom 16").status == 2);
  CHECK(run_render("--phantom 16 -o " + temp_path("x.tiff")).status == 2);
}

TEST_CASE("fwvr-render --help lists every kernel, wavelet and storage", "[cmd]") {
  const Run r = run_render("--help");
  CHECK(r.status == 0);
  for (const char* name : {"nearest", "linear", "cubic", "bspline", "kb", "es", "haar", "spline2",
                           "cdf97", "float", "int16", "half"})
    CHECK(r.output.find(name) != std::string::npos);
}

TEST_CASE("fwvr-render writes FVR, analytic and staged images that agree", "[cmd]") {
  // 64^3 phantom, cubic at 20 % padding against the exact analytic projection
  // of the unsmoothed phantom. At 64^3 the voxelisation alone (B-spline
  // smoothing, half-voxel sampling of the edges) is 3.7-4.4 % NRMSE off the
  // unsmoothed projection (tests/server/phantom_test.cpp); FVR adds its
  // interpolation error; measured 7.1 % for this view. The bound 9 % still
  // catches a wrong geometry: the same image mirrored or shifted by two pixels
  // is checked to exceed it. The staged run's last stage must equal the plain FVR image within
  // the quantiser's error (16-bit per band: ~1e-4 of the band range).
  const std::string fvr = temp_path("fvr.exr"), exact = temp_path("exact.pfm"),
                    staged = temp_path("staged.exr");
  const std::string view = " --phantom 64 --direction 1,0.3,0.2";
  REQUIRE(run_render(view + " -o " + fvr).status == 0);
  REQUIRE(run_render(view + " --analytic -o " + exact).status == 0);
  const Run s = run_render(view + " --levels 2 --stages -o " + staged);
  INFO(s.output);
  REQUIRE(s.status == 0);
  CHECK(s.output.find("stage 2") != std::string::npos);
  const fwvr::Image a = fwvr::read_image(fvr), b = fwvr::read_image(exact),
                    c = fwvr::read_image(staged);
  REQUIRE(a.width == 64);
  REQUIRE(b.width == 64);
  CHECK(fwvr::nrmse(a, b) < 0.09);
  fwvr::Image mirrored = a, shifted = a;
  for (int r = 0; r < a.height; ++r)
    for (int col = 0; col < a.width; ++col) {
      mirrored.at(col, r) = a.at(a.width - 1 - col, r);
      shifted.at(col, r) = a.at((col + 2) % a.width, r);
    }
  CHECK(fwvr::nrmse(mirrored, b) > 0.09);
  CHECK(fwvr::nrmse(shifted, b) > 0.09);
  CHECK(fwvr::nrmse(c, a) < 1e-3);
  for (int k = 0; k <= 2; ++k)
    CHECK(std::filesystem::exists(temp_path("staged_stage" + std::to_string(k) + ".exr")));
  // PNG output exists and is a PNG.
  const std::string png = temp_path("fvr.png");
  REQUIRE(run_render(view + " -o " + png).status == 0);
  FILE* f = std::fopen(png.c_str(), "rb");
  REQUIRE(f);
  unsigned char sig[8];
  REQUIRE(std::fread(sig, 1, 8, f) == 8);
  std::fclose(f);
  CHECK(sig[1] == 'P');
  CHECK(sig[2] == 'N');
  CHECK(sig[3] == 'G');
}

TEST_CASE("fwvr-render's defaults: the phantom within 1.2x of kb6 @ 20 %", "[cmd]") {
  // Default flags (kernel, padding, field of view) against the analytic
  // projection, at a direction of this test's own, and the same view with
  // kb6 @ 20 % (docs/results.md: the voxelisation floor). The paper's cubic
  // @ 20 % is checked to miss the bound, so it can fail.
  const std::string view = " --phantom 64 --direction 0.4,1,-0.3 --up 0.1,0,1";
  const std::string def = temp_path("def.exr"), kb6 = temp_path("kb6.exr"), cubic = temp_path("cubic.exr"),
                    exact = temp_path("def_exact.exr");
  const Run d = run_render(view + " -o " + def);
  INFO(d.output);
  REQUIRE(d.status == 0);
  REQUIRE(run_render(view + " --interp kb6 --pad 0.2 -o " + kb6).status == 0);
  REQUIRE(run_render(view + " --interp cubic --pad 0.2 -o " + cubic).status == 0);
  REQUIRE(run_render(view + " --analytic -o " + exact).status == 0);
  const fwvr::Image e = fwvr::read_image(exact);
  const double nd = fwvr::nrmse(fwvr::read_image(def), e), nk = fwvr::nrmse(fwvr::read_image(kb6), e),
               nc = fwvr::nrmse(fwvr::read_image(cubic), e);
  INFO("default " << nd << ", kb6 " << nk << ", cubic " << nc);
  CHECK(nd <= 1.2 * nk);
  CHECK(nc > 1.2 * nk);
}

TEST_CASE("fwvr-render refuses a ghosted field of view, naming --pad and --fit", "[cmd]") {
  // 64^3 at pad 0.2 has P = 80: 128 px at s = 1 reaches 64 voxels off centre,
  // past the first copy (80 - 32 = 48). cubic lets copies through: refused;
  // es6 (the default) suppresses them: rendered.
  const Run r = run_render("--phantom 64 --interp cubic --size 128 --pixel 1 -o " + temp_path("wide.exr"));
  INFO(r.output);
  CHECK(r.status == 2);
  CHECK(r.output.find("--pad") != std::string::npos);
  CHECK(r.output.find("--fit") != std::string::npos);
  CHECK(r.output.find(" pad (") == std::string::npos);  // refused before the spectrum build's steps
  CHECK(run_render("--phantom 64 --size 128 --pixel 1 -o " + temp_path("wide.exr")).status == 0);
  CHECK(run_render("--phantom 64 --fit --pixel 1 -o " + temp_path("wide.exr")).status == 2);
}

TEST_CASE("fwvr-render creates the output folder", "[cmd]") {
  const auto dir = std::filesystem::path(temp_path("new")) / "deeper";
  std::filesystem::remove_all(dir.parent_path());
  const Run r = run_render("--phantom 16 -o " + (dir / "x.png").string());
  INFO(r.output);
  CHECK(r.status == 0);
  CHECK(std::filesystem::exists(dir / "x.png"));
}

TEST_CASE("fwvr-render logs each preprocessing step at info, --log-level filters it", "[cmd][log]") {
  const std::string out = " -o " + temp_path("steps.exr");
  const Run r = run_render("--phantom 16" + out);
  INFO(r.output);
  REQUIRE(r.status == 0);
  const char* steps[] = {"step 1/6 load", "step 2/6 plan (load took", "step 3/6 pad (plan took",
                         "step 4/6 fft (pad took", "step 5/6 store (fft took", "step 6/6 view (store took",
                         "done (view took"};
  size_t at = 0;
  for (const char* s : steps) {  // each once, in this order, as info lines of the "render" logger
    INFO(s);
    const size_t p = r.output.find(std::string("info [render] phantom 16^3: ") + s);
    CHECK(p != std::string::npos);
    CHECK(p >= at);
    if (p != std::string::npos) at = p;
  }
  for (const char* level : {"warn", "error", "off"}) {
    INFO(level);
    const Run q = run_render("--phantom 16 --log-level " + std::string(level) + out);
    CHECK(q.status == 0);
    CHECK(q.output.find("[render]") == std::string::npos);
    CHECK(q.output.find("wrote") != std::string::npos);  // the report on stdout stays
  }
  for (const char* level : {"trace", "debug", "info"}) {
    INFO(level);
    const Run q = run_render("--phantom 16 --log-level " + std::string(level) + out);
    CHECK(q.status == 0);
    CHECK(q.output.find("step 6/6 view") != std::string::npos);
  }
  // --analytic builds no spectrum: its two steps are numbered out of two.
  const Run a = run_render("--phantom 16 --analytic" + out);
  INFO(a.output);
  REQUIRE(a.status == 0);
  CHECK(a.output.find("info [render] phantom 16^3: step 2/2 analytic (load took") != std::string::npos);
  CHECK(a.output.find("?/") == std::string::npos);
}

TEST_CASE("fwvr-render --tolerance prints the method it chose and refuses what the memory cannot reach", "[cmd]") {
  const Run d = run_render("--phantom 32 -o " + temp_path("tol_default.exr"));
  INFO(d.output);
  REQUIRE(d.status == 0);
  CHECK(d.output.find("method     es6") != std::string::npos);  // the default tolerance's choice
  CHECK(d.output.find("(tolerance 0.0001)") != std::string::npos);
  const Run loose = run_render("--phantom 32 --tolerance 0.05 -o " + temp_path("tol_loose.exr"));
  INFO(loose.output);
  REQUIRE(loose.status == 0);
  CHECK(loose.output.find("predicted error") != std::string::npos);
  CHECK(loose.output.find("method     es6") == std::string::npos);  // a cheaper one
  // --interp/--pad override: the method as given, still with its prediction.
  const Run given = run_render("--phantom 32 --interp cubic -o " + temp_path("tol_cubic.exr"));
  INFO(given.output);
  REQUIRE(given.status == 0);
  CHECK(given.output.find("method     cubic @ pad 0.20 float") != std::string::npos);
  CHECK(given.output.find("(as given)") != std::string::npos);
  // Beyond what the default memory (float at pad 0.2) reaches.
  const Run refused = run_render("--phantom 32 --tolerance 1e-7 -o " + temp_path("tol_refused.exr"));
  INFO(refused.output);
  CHECK(refused.status == 2);
  CHECK(refused.output.find("best reachable") != std::string::npos);
  CHECK(refused.output.find("--spectrum-memory") != std::string::npos);
  CHECK(run_render("--phantom 32 --tolerance 1e-6 --spectrum-memory 1e9 -o " + temp_path("tol_tight.exr")).status == 0);
  // Bad values stop at the command line (exit 2, the option named, no render).
  for (const std::string bad : {"0", "1", "-1e-3", "nan", "inf", "abc", "1e-3x"}) {
    const Run r = run_render("--phantom 32 --tolerance " + bad + " -o " + temp_path("tol_bad.exr"));
    INFO(bad << ": " << r.output);
    CHECK(r.status == 2);
    CHECK(r.output.find("--tolerance") != std::string::npos);
    CHECK(r.output.find("method ") == std::string::npos);
  }
  CHECK(run_render("--phantom 32 --max-pad 0.1 -o " + temp_path("tol_bad.exr")).status == 2);
  CHECK(run_render("--phantom 32 --spectrum-memory -5 -o " + temp_path("tol_bad.exr")).status == 2);
  const Run help = run_render("--help");
  CHECK(help.status == 0);
  CHECK(help.output.find("--tolerance") != std::string::npos);
  CHECK(help.output.find("--max-pad") != std::string::npos);
  CHECK(help.output.find("--spectrum-memory") != std::string::npos);
}
