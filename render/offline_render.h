#pragma once
// The offline renderer behind fwvr-render, and the reference the streaming
// server is tested against: one volume (file, raw or built-in phantom), one
// spectrum, one view, through exactly the stages a client sees.
//
//   J = 0:  A_0 = extract_slice(...), image = c2r(A_0) / M^2  (plain FVR);
//   J >= 1, raw coding: A_0 -> FWD -> quantise every band to int16 ->
//           dequantise -> nonpyramidal FWR into a progressive image; stage 0
//           is the level-J approximation, stage s adds the details of level
//           J - s + 1, the last stage is the full-resolution image of the
//           quantised stream;
//   J >= 1, coded (the default): A_0 -> FWD -> band encoder
//           (server/band_encoder.h) -> packets -> band decoder -> FWR; the
//           stages are prefixes of the coded stream: the first packet, then
//           twice as many bytes, four times, ..., and the whole selected
//           prefix (byte budget, target PSNR or the whole stream) last.

#include <array>
#include <functional>
#include <ostream>
#include <string>
#include <vector>

#include "common/geometry.h"
#include "common/image.h"
#include "server/phantom.h"
#include "server/volume.h"
#include "server/volume_io.h"
#include "common/wavelet_filters.h"
#include "server/interpolation_kernel.h"
#include "server/method_choice.h"
#include "server/spectrum.h"

namespace fwvr {

struct RenderOptions {
  // Input: exactly one of volume_path (with raw set for headerless files) or phantom_size > 0.
  std::string volume_path;
  bool raw = false;
  RawVolumeSpec raw_spec;
  int phantom_size = 0;
  PhantomDensities densities = PhantomDensities::kHighContrast;
  // CT numbers to attenuation (server/volume_io.h): auto = a DICOM CT series.
  HuMode hu = HuMode::kAuto;

  // View (common/geometry.h) in patient coordinates (LPS, server/volume.h);
  // the default looks at the patient from the front (anterior to posterior)
  // with superior up, so screen right is the patient's left. size 0: the
  // largest volume dimension rounded up to a multiple of 2^max(J, 1); pixel
  // 0: fit the volume (server/field_of_view.h).
  Vec3 direction{0, 1, 0};
  Vec3 up{0, 0, 1};
  int size = 0;
  double pixel = 0;

  SpectrumOptions spectrum;  // pad, storage, kernel (the interpolation kernel), threads, effort
  // The method choice (server/method_choice.h): with method.tolerance > 0 the
  // rule picks spectrum.kernel, pad and storage (the parts marked fixed are
  // kept); either way RenderResult::method is the method with its predicted error.
  MethodOptions method;
  Wavelet wavelet = Wavelet::kHaar;
  int levels = 0;            // J
  bool coded = true;         // coded stream (false: the raw int16 bands)
  double final_psnr_db = 80; // coded: CodingOptions::final_psnr_db
  uint64_t byte_budget = 0;  // coded: stop after this many bytes (0: none)
  double target_psnr_db = 0; // coded: stop at this estimated PSNR (0: none)
  bool analytic = false;     // phantom only: the exact projection instead of FVR
  // Called as each step starts: "load", the spectrum build's
  // kSpectrumBuildSteps (unless spectrum.progress is set), then "view" (slice,
  // wavelet stages, inverse FFTs) or "analytic". Null: nothing is reported.
  std::function<void(const char* step)> progress;
};

// The steps `progress` names, in order: load, the spectrum's build steps,
// view; with the analytic projection only load and analytic.
std::vector<std::string> render_steps(bool analytic = false);

struct RenderStage {
  int level = 0;          // finest level whose details are included (J + 1: approximation only)
  size_t bytes = 0;       // payload received so far (raw: 2 bytes per component)
  double psnr_db = 0;     // coded: the encoder's estimate (server/band_encoder.h); raw: 0
  Image image;
};

struct RenderTimings {
  double load_ms = 0, spectrum_ms = 0, slice_ms = 0, fwd_ms = 0, quantise_ms = 0,
         reconstruct_ms = 0, ifft_ms = 0, encode_ms = 0, decode_ms = 0;
  SpectrumBuildStats spectrum_steps;
};

struct RenderResult {
  Image image;                       // the final picture
  std::vector<RenderStage> stages;   // J >= 1 only
  int size = 0;
  double pixel = 0;
  std::array<int, 3> volume_dims{0, 0, 0};
  std::array<int, 3> padded_dims{0, 0, 0};
  size_t spectrum_bytes = 0;
  MethodChoice method;               // not set for --analytic
  RenderTimings timings;
};

// Throws fwvr::Error for inconsistent options (see fwvr-render --help).
RenderResult render_offline(const RenderOptions& options);

}  // namespace fwvr
