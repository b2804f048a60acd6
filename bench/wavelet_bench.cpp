// Wavelet stack benchmark: FWD, pyramidal FWR, nonpyramidal add of all bands,
// quantise and dequantise of all bands, at M = 256 and 512 with J = 3, for
// every wavelet, each as a ratio to the bare FFTW c2r of the same M (planned
// with FFTW_MEASURE, measured in the same run). Single thread. Median of
// `repeats` runs (the first argument, default 31). CSV on stdout:
//   op,wavelet,M,J,median_s,c2r_median_s,ratio

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <random>
#include <vector>

#include "common/cli.h"
#include "client/dequantiser.h"
#include "client/fourier_wavelet_reconstruction.h"
#include "common/fft.h"
#include "common/half_spectrum.h"
#include "common/wavelet_filters.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/quantiser.h"

using namespace fwvr;

namespace {

// Median wall time of `body`; `prepare` runs untimed before each repeat.
double median_seconds(int repeats, const std::function<void()>& prepare, const std::function<void()>& body) {
  std::vector<double> t;
  for (int i = 0; i < repeats; ++i) {
    prepare();
    const auto t0 = std::chrono::steady_clock::now();
    body();
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::nth_element(t.begin(), t.begin() + t.size() / 2, t.end());
  return t[t.size() / 2];
}

HalfSpectrum random_spectrum(int M) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> uni(0.f, 1.f);
  AlignedVector<float> img(static_cast<size_t>(M) * M);
  for (float& p : img) p = uni(rng);
  HalfSpectrum s(M);
  FftPlan::r2c_3d(1, M, M, FftEffort::kEstimate).execute_r2c(img.data(), s.data());
  return s;
}

}  // namespace

int run_bench(int argc, char** argv) {
  int repeats = 31;
  CLI::App app{"fwvr-wavelet-bench: FWD, FWR, quantise and dequantise against the bare c2r, CSV on stdout.",
               "fwvr-wavelet-bench"};
  setup_app(app);
  app.add_option("repeats", repeats, "Timed runs per row (median)")->check(CLI::Range(1, 100000));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  const int J = 3;
  std::printf("op,wavelet,M,J,median_s,c2r_median_s,ratio\n");
  for (int M : {256, 512}) {
    const HalfSpectrum a0 = random_spectrum(M);
    // Bare c2r: input re-copied untimed (multi-dimensional c2r destroys it).
    FftPlan plan = FftPlan::c2r_2d(M, M, FftEffort::kMeasure);
    AlignedVector<cfloat> in(a0.count());
    AlignedVector<float> out(static_cast<size_t>(M) * M);
    const double c2r = median_seconds(
        repeats, [&] { std::copy(a0.data(), a0.data() + a0.count(), in.begin()); },
        [&] { plan.execute_c2r(in.data(), out.data()); });
    auto row = [&](const char* op, Wavelet w, double t) {
      std::printf("%s,%s,%d,%d,%.6g,%.6g,%.3f\n", op, wavelet_name(w).c_str(), M, J, t, c2r, t / c2r);
    };
    for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
      const FilterBank bank = make_filter_bank(w, M);
      const auto nothing = [] {};
      WaveletBands bands;
      row("fwd", w, median_seconds(repeats, nothing, [&] { bands = fourier_wavelet_decompose(a0, bank, J); }));
      HalfSpectrum rec;
      row("fwr_pyramidal", w, median_seconds(repeats, nothing, [&] { rec = reconstruct_pyramidal(bands, bank); }));
      const NonpyramidalReconstructor nonpyr(bank, J);
      HalfSpectrum acc(M);
      row("nonpyramidal_add_all", w, median_seconds(repeats, [&] { acc.fill_zero(); }, [&] {
            nonpyr.add(acc, J, BandKind::kApproximation, bands.approximation);
            for (int j = J; j >= 1; --j)
              for (int d = 0; d < 3; ++d) nonpyr.add(acc, j, static_cast<BandKind>(d + 1), bands.details[j - 1][d]);
          }));
      std::vector<QuantisedBand> q;
      row("quantise", w, median_seconds(repeats, [&] { q.clear(); }, [&] {
            q.push_back(quantise_band(bands.approximation, J, BandKind::kApproximation));
            for (int j = J; j >= 1; --j)
              for (int d = 0; d < 3; ++d) q.push_back(quantise_band(bands.details[j - 1][d], j, static_cast<BandKind>(d + 1)));
          }));
      std::vector<HalfSpectrum> dq(q.size());
      row("dequantise", w, median_seconds(repeats, nothing, [&] {
            for (size_t i = 0; i < q.size(); ++i) dq[i] = dequantise_band(q[i]);
          }));
    }
  }
  return 0;
}

int main(int argc, char** argv) { return run_program("fwvr-wavelet-bench", run_bench, argc, argv); }
