// fwvr-render's coded and raw paths (--coding, --budget, --target-psnr): the
// coded stages are byte prefixes of one stream, the raw stages the int16
// bands level by level, and both end close to the plain FVR image.

#include <catch2/catch.hpp>

#include <array>
#include <cstdio>
#include <filesystem>
#include <regex>
#include <string>
#include <vector>

#include "common/image_io.h"
#include "render/image_metrics.h"
#include "tests/support/program_run.h"

namespace {

using Run = fwvr::testing::ProgramRun;
using fwvr::testing::run_render;

std::string temp_path(const std::string& name) { return fwvr::testing::temp_path("fwvr_render_coding_test", name); }

// The byte counts of the "stage k  level j, N bytes" lines.
std::vector<long> stage_bytes(const std::string& out) {
  std::vector<long> bytes;
  const std::regex re("stage [0-9]+  level [0-9]+, ([0-9]+) bytes");
  for (auto it = std::sregex_iterator(out.begin(), out.end(), re); it != std::sregex_iterator(); ++it)
    bytes.push_back(std::stol((*it)[1].str()));
  return bytes;
}

}  // namespace

TEST_CASE("fwvr-render --coding: coded stages are growing byte prefixes, raw ones the levels", "[cmd]") {
  const std::string view = " --phantom 64 --direction 1,0.3,0.2 --levels 2";
  const std::string fvr = temp_path("fvr.exr"), coded = temp_path("coded.exr"), raw = temp_path("raw.exr"),
                    cut = temp_path("cut.exr");
  REQUIRE(run_render(" --phantom 64 --direction 1,0.3,0.2 -o " + fvr).status == 0);
  const Run c = run_render(view + " --stages -o " + coded);
  INFO(c.output);
  REQUIRE(c.status == 0);
  const std::vector<long> cb = stage_bytes(c.output);
  // First packet (<= 600 bytes), then doubling prefixes: at least 3 stages.
  REQUIRE(cb.size() >= 3);
  CHECK(cb[0] <= 600);
  for (size_t k = 1; k < cb.size(); ++k) CHECK(cb[k] > cb[k - 1]);

  const Run r = run_render(view + " --coding raw --stages -o " + raw);
  INFO(r.output);
  REQUIRE(r.status == 0);
  CHECK(stage_bytes(r.output).size() == 3);  // A_2, level 2, level 1

  // Both end near the plain FVR image: coded at the default final step (80 dB
  // aimed, 78-84 dB measured), raw at its int16 error (~1e-4 of a band's range).
  const fwvr::Image a = fwvr::read_image(fvr);
  CHECK(fwvr::psnr(fwvr::read_image(coded), a) > 74);
  CHECK(fwvr::nrmse(fwvr::read_image(raw), a) < 1e-3);
  // The raw stream: 2 bytes per component of every band (8832 here); the coded one 3429.
  CHECK(cb.back() * 2 < stage_bytes(r.output).back());

  // A budget stops the stream; its picture is worse than the whole stream's.
  const Run b = run_render(view + " --budget 800 -o " + cut);
  INFO(b.output);
  REQUIRE(b.status == 0);
  const std::vector<long> bb = stage_bytes(b.output);
  REQUIRE_FALSE(bb.empty());
  CHECK(bb.back() <= 800);
  CHECK(fwvr::psnr(fwvr::read_image(cut), a) < fwvr::psnr(fwvr::read_image(coded), a));

  CHECK(run_render(view + " --coding zip -o " + cut).status == 2);
  CHECK(run_render(view + " --budget 3 -o " + cut).status == 2);
}
