#include "common/fft.h"

#include <fftw3.h>

#include <mutex>
#include <utility>

#include "common/error.h"

namespace fwvr {
namespace {

std::mutex& planner_mutex() {
  static std::mutex m;
  return m;
}

std::string& wisdom_file() {
  static std::string path;
  return path;
}

void ensure_threads_locked() {
  static bool done = false;
  if (!done) {
    if (fftwf_init_threads() == 0) throw Error("fftwf_init_threads failed");
    done = true;
  }
}

fftwf_plan checked(fftwf_plan p, const char* what) {
  if (!p) throw Error(std::string("FFTW could not plan ") + what);
  return p;
}

unsigned flags_for(FftEffort effort) {
  return effort == FftEffort::kMeasure ? FFTW_MEASURE : FFTW_ESTIMATE;
}

}  // namespace

void init_fft(const std::string& wisdom_path) {
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  wisdom_file() = wisdom_path;
  if (!wisdom_path.empty()) fftwf_import_wisdom_from_filename(wisdom_path.c_str());  // absent file: fine
}

void save_fft_wisdom() {
  std::lock_guard<std::mutex> lock(planner_mutex());
  if (!wisdom_file().empty() && !fftwf_export_wisdom_to_filename(wisdom_file().c_str()))
    throw Error("cannot write FFTW wisdom file " + wisdom_file());
}

FftPlan::~FftPlan() {
  if (plan_) {
    std::lock_guard<std::mutex> lock(planner_mutex());  // destroy_plan touches planner state
    fftwf_destroy_plan(plan_);
  }
}

FftPlan::FftPlan(FftPlan&& other) noexcept : plan_(std::exchange(other.plan_, nullptr)) {}

FftPlan& FftPlan::operator=(FftPlan&& other) noexcept {
  if (this != &other) {
    FftPlan old(std::move(*this));
    plan_ = std::exchange(other.plan_, nullptr);
  }
  return *this;
}

FftPlan FftPlan::r2c_3d(int n0, int n1, int n2, FftEffort effort, int threads) {
  require(n0 > 0 && n1 > 0 && n2 > 0, "FFT sizes must be positive");
  AlignedVector<float> in(static_cast<size_t>(n0) * n1 * n2);
  AlignedVector<cfloat> out(static_cast<size_t>(n0) * n1 * (n2 / 2 + 1));
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(threads);
  return FftPlan(checked(fftwf_plan_dft_r2c_3d(n0, n1, n2, in.data(),
                                               reinterpret_cast<fftwf_complex*>(out.data()),
                                               flags_for(effort)),
                         "r2c 3-D"));
}

FftPlan FftPlan::r2c_3d_in_place_rows(int n0, int n1, int n2, int row, int offset, FftEffort effort, int threads) {
  require(n0 > 0 && n1 > 0 && n2 > 0, "FFT sizes must be positive");
  require(offset >= 0 && row >= offset + n2 / 2 + 1, "in-place r2c: rows too short for their offset");
  AlignedVector<cfloat> a(static_cast<size_t>(n0) * n1 * row);
  const int n[3] = {n0, n1, n2};
  const int in_embed[3] = {n0, n1, 2 * row}, out_embed[3] = {n0, n1, row};
  cfloat* out = a.data() + offset;
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(threads);
  return FftPlan(checked(fftwf_plan_many_dft_r2c(3, n, 1, reinterpret_cast<float*>(out), in_embed, 1, 0,
                                                 reinterpret_cast<fftwf_complex*>(out), out_embed, 1, 0,
                                                 flags_for(effort)),
                         "in-place r2c 3-D on padded rows"));
}

FftPlan FftPlan::c2r_2d(int n0, int n1, FftEffort effort, int threads) {
  require(n0 > 0 && n1 > 0, "FFT sizes must be positive");
  AlignedVector<cfloat> in(static_cast<size_t>(n0) * (n1 / 2 + 1));
  AlignedVector<float> out(static_cast<size_t>(n0) * n1);
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(threads);
  return FftPlan(checked(fftwf_plan_dft_c2r_2d(n0, n1, reinterpret_cast<fftwf_complex*>(in.data()),
                                               out.data(), flags_for(effort)),
                         "c2r 2-D"));
}

FftPlan FftPlan::c2c_2d(int n0, int n1, int sign, FftEffort effort, int threads) {
  require(n0 > 0 && n1 > 0, "FFT sizes must be positive");
  AlignedVector<cfloat> in(static_cast<size_t>(n0) * n1), out(in.size());
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(threads);
  return FftPlan(checked(fftwf_plan_dft_2d(n0, n1, reinterpret_cast<fftwf_complex*>(in.data()),
                                           reinterpret_cast<fftwf_complex*>(out.data()),
                                           sign < 0 ? FFTW_FORWARD : FFTW_BACKWARD,
                                           flags_for(effort)),
                         "c2c 2-D"));
}

void FftPlan::execute_r2c(float* in, cfloat* out) const {
  fftwf_execute_dft_r2c(plan_, in, reinterpret_cast<fftwf_complex*>(out));
}
void FftPlan::execute_c2r(cfloat* in, float* out) const {
  fftwf_execute_dft_c2r(plan_, reinterpret_cast<fftwf_complex*>(in), out);
}
void FftPlan::execute_c2c(cfloat* in, cfloat* out) const {
  fftwf_execute_dft(plan_, reinterpret_cast<fftwf_complex*>(in),
                    reinterpret_cast<fftwf_complex*>(out));
}

int next_fast_size(int n) {
  require(n >= 1 && n <= (1 << 20), "FFT length out of range: " + std::to_string(n));
  for (int m = n + (n & 1);; m += 2) {
    int r = m;
    for (int p : {2, 3, 5, 7})
      while (r % p == 0) r /= p;
    if (r == 1) return m;
  }
}

}  // namespace fwvr
