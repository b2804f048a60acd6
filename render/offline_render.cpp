#include "render/offline_render.h"

#include <algorithm>
#include <cmath>

#include "client/band_decoder.h"
#include "client/progressive_image.h"
#include "common/error.h"
#include "common/image_synthesis.h"
#include "common/timing.h"
#include "server/band_encoder.h"
#include "server/field_of_view.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/quantiser.h"
#include "server/slice_extractor.h"

namespace fwvr {
namespace {

using Clock = SteadyClock;

Volume load_input(const RenderOptions& o) {
  const bool file = !o.volume_path.empty();
  require(file != (o.phantom_size > 0), "give exactly one of --volume PATH and --phantom N");
  if (!file) {
    require(o.phantom_size >= 8 && o.phantom_size <= 1024,
            "--phantom N must be in [8, 1024], got " + std::to_string(o.phantom_size));
    return voxelise_phantom({o.phantom_size, o.phantom_size, o.phantom_size}, o.densities);
  }
  Volume v = o.raw ? read_raw_volume(o.volume_path, o.raw_spec) : read_volume(o.volume_path);
  hounsfield_to_attenuation(v, o.hu);
  return v;
}

// Coded path: stages at the first packet's end, then doubling byte counts,
// and the end of the selected prefix.
void render_coded(const WaveletBands& bands, const FilterBank& bank, const RenderOptions& o, RenderResult& result) {
  CodingOptions co;
  co.final_psnr_db = o.final_psnr_db;
  co.byte_budget = o.byte_budget;
  co.target_psnr_db = o.target_psnr_db;
  auto t0 = Clock::now();
  const EncodedView coded = encode_view(bands, bank, co);
  result.timings.encode_ms = ms_since(t0);
  require(!coded.packets.empty(), "--budget is smaller than the first step of the coded stream");
  BandDecoder decoder(coded.layout);
  ProgressiveImage progressive(bank, o.levels);
  const uint64_t end = coded.packets.back().offset + coded.packets.back().length;
  uint64_t stage_end = 0;  // the first packet alone
  size_t next = 0;
  while (next < coded.packets.size()) {
    t0 = Clock::now();
    const CodedPacket* last = nullptr;
    // At least one packet, then every packet that ends within the stage.
    while (next < coded.packets.size() &&
           (last == nullptr || coded.packets[next].offset + coded.packets[next].length <= stage_end)) {
      last = &coded.packets[next];
      decoder.feed(last->offset, coded.payload(*last), last->steps);
      ++next;
    }
    result.timings.decode_ms += ms_since(t0);
    t0 = Clock::now();
    decoder.refine(progressive);
    result.timings.reconstruct_ms += ms_since(t0);
    t0 = Clock::now();
    RenderStage stage{o.levels + 1 - progressive.stage(), static_cast<size_t>(last->offset + last->length),
                      last->psnr_db, progressive.image()};
    result.timings.ifft_ms += ms_since(t0);
    result.stages.push_back(std::move(stage));
    stage_end = std::min(end, 2 * static_cast<uint64_t>(result.stages.back().bytes));
  }
  result.image = result.stages.back().image;
}

}  // namespace

std::vector<std::string> render_steps(bool analytic) {
  std::vector<std::string> steps{"load"};
  if (analytic) {
    steps.emplace_back("analytic");
    return steps;
  }
  steps.insert(steps.end(), std::begin(kSpectrumBuildSteps), std::end(kSpectrumBuildSteps));
  steps.emplace_back("view");
  return steps;
}

RenderResult render_offline(const RenderOptions& o) {
  require(o.levels >= 0, "--levels must be >= 0");
  require(!o.analytic || o.phantom_size > 0, "--analytic needs --phantom N");
  require(o.size == 0 || (o.size >= 2 && o.size <= 8192 && o.size % 2 == 0),
          "--size must be even and in [2, 8192], got " + std::to_string(o.size));
  require(o.pixel == 0 || (std::isfinite(o.pixel) && o.pixel > 0),
          "--pixel must be a positive number");

  RenderResult result;
  const ViewBasis basis = make_view_basis(o.direction, o.up);

  const auto step = [&o](const char* name) {
    if (o.progress) o.progress(name);
  };
  auto t0 = Clock::now();
  step("load");
  const Volume volume = load_input(o);
  result.timings.load_ms = ms_since(t0);
  result.volume_dims = volume.dims;
  result.size = o.size ? o.size : default_image_size(volume.dims, o.levels);
  result.pixel = o.pixel ? o.pixel : fit_pixel(volume.dims, volume.spacing, result.size);
  if (o.levels > 0) check_levels(o.wavelet, result.size, o.levels);
  // The view is given in patient coordinates; the spectrum is of the grid.
  const ViewBasis grid_basis = to_volume_frame(basis, volume.direction);

  if (o.analytic) {
    step("analytic");
    result.image = project_phantom(head_phantom(o.densities), volume.dims, basis, result.size,
                                   result.pixel);
    return result;
  }

  SpectrumOptions spectrum_options = o.spectrum;
  result.method = resolve_method(volume, o.method, spectrum_options);
  // Before the build, with the chosen pad and kernel: a refused view costs no FFT.
  check_field_of_view(planned_period(volume.dims, volume.spacing, spectrum_options.pad), spectrum_options.kernel,
                      grid_basis, result.size, result.pixel);
  t0 = Clock::now();
  if (!spectrum_options.progress) spectrum_options.progress = o.progress;
  const Spectrum spectrum = Spectrum::build(volume, spectrum_options, &result.timings.spectrum_steps);
  result.timings.spectrum_ms = ms_since(t0);
  result.padded_dims = spectrum.padded_dims();
  result.spectrum_bytes = spectrum.bytes_held();
  check_measured_storage(result.method, spectrum.storage_error(), o.method.tolerance);

  step("view");
  SliceRequest request{grid_basis, result.size, result.pixel, spectrum_options.kernel};
  t0 = Clock::now();
  const HalfSpectrum a0 = extract_slice(spectrum, request, o.spectrum.threads);
  result.timings.slice_ms = ms_since(t0);

  if (o.levels == 0) {
    ImageSynthesiser synth(result.size);
    t0 = Clock::now();
    result.image = synth.synthesise(a0);
    result.timings.ifft_ms = ms_since(t0);
    return result;
  }

  const FilterBank bank = make_filter_bank(o.wavelet, result.size);
  t0 = Clock::now();
  const WaveletBands bands = fourier_wavelet_decompose(a0, bank, o.levels);
  result.timings.fwd_ms = ms_since(t0);

  if (o.coded) {
    render_coded(bands, bank, o, result);
    return result;
  }

  // Quantise in streaming order; stage 0 is A_J, stage s the details of level J + 1 - s.
  std::vector<std::vector<QuantisedBand>> stream(o.levels + 1);  // one entry per stage
  t0 = Clock::now();
  for (const BandSlot& b : stream_order(result.size, o.levels, 1)) {
    const size_t stage = b.kind == BandKind::kApproximation ? 0 : static_cast<size_t>(o.levels + 1 - b.level);
    stream[stage].push_back(quantise_band(band_of(bands, b), b.level, b.kind));
  }
  result.timings.quantise_ms = ms_since(t0);

  ProgressiveImage progressive(bank, o.levels);
  size_t bytes = 0;
  for (size_t s = 0; s < stream.size(); ++s) {
    t0 = Clock::now();
    for (const QuantisedBand& q : stream[s]) {
      progressive.add(q);
      bytes += q.values.size() * sizeof(int16_t);
    }
    result.timings.reconstruct_ms += ms_since(t0);
    t0 = Clock::now();
    RenderStage stage{o.levels + 1 - static_cast<int>(s), bytes, 0.0, progressive.image()};
    result.timings.ifft_ms += ms_since(t0);
    result.stages.push_back(std::move(stage));
  }
  result.image = result.stages.back().image;
  return result;
}

}  // namespace fwvr
