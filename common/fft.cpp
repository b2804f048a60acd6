#include "common/fft.h"

#include <fftw3.h>

#include <sys/mman.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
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

// Anonymous memory for a planner: zero pages until written, no huge pages
// (a measuring planner writes a few elements per page of a strided span).
class ScratchMapping {
 public:
  explicit ScratchMapping(size_t bytes) : bytes_(std::max<size_t>(bytes, 1)) {
    p_ = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (p_ == MAP_FAILED) throw Error("cannot map " + std::to_string(bytes_ >> 20) + " MiB of FFT planning scratch");
    madvise(p_, bytes_, MADV_NOHUGEPAGE);  // advice only
  }
  ~ScratchMapping() { munmap(p_, bytes_); }
  ScratchMapping(const ScratchMapping&) = delete;
  ScratchMapping& operator=(const ScratchMapping&) = delete;
  void* data() const { return p_; }

 private:
  size_t bytes_;
  void* p_;
};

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

FftPlan FftPlan::r2c_1d_in_place(int n, FftEffort effort) {
  require(n > 0, "FFT sizes must be positive");
  ScratchMapping scratch(static_cast<size_t>(n / 2 + 1) * sizeof(cfloat));
  cfloat* a = static_cast<cfloat*>(scratch.data());
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(1);
  return FftPlan(checked(fftwf_plan_dft_r2c_1d(n, reinterpret_cast<float*>(a), reinterpret_cast<fftwf_complex*>(a),
                                               flags_for(effort)),
                         "in-place r2c 1-D"));
}

FftPlan FftPlan::c2c_1d_many_in_place(int n, int howmany, int stride, int dist, int sign, FftEffort effort) {
  require(n > 0 && howmany > 0 && stride > 0 && dist > 0, "FFT sizes and strides must be positive");
  const size_t span = static_cast<size_t>(n - 1) * stride + static_cast<size_t>(howmany - 1) * dist + 1;
  ScratchMapping scratch(span * sizeof(cfloat));
  auto* a = static_cast<fftwf_complex*>(scratch.data());
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(1);
  return FftPlan(checked(fftwf_plan_many_dft(1, &n, howmany, a, nullptr, stride, dist, a, nullptr, stride, dist,
                                             sign < 0 ? FFTW_FORWARD : FFTW_BACKWARD, flags_for(effort)),
                         "in-place c2c 1-D (many)"));
}

FftPlan FftPlan::c2c_1d_many(int n, int howmany, int stride, int dist, int sign, FftEffort effort) {
  require(n > 0 && howmany > 0 && stride > 0 && dist > 0, "FFT sizes and strides must be positive");
  const size_t span = static_cast<size_t>(n - 1) * stride + static_cast<size_t>(howmany - 1) * dist + 1;
  AlignedVector<cfloat> in(span), out(span);
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(1);
  return FftPlan(checked(fftwf_plan_many_dft(1, &n, howmany, reinterpret_cast<fftwf_complex*>(in.data()), nullptr,
                                             stride, dist, reinterpret_cast<fftwf_complex*>(out.data()), nullptr,
                                             stride, dist, sign < 0 ? FFTW_FORWARD : FFTW_BACKWARD,
                                             flags_for(effort)),
                         "c2c 1-D (many)"));
}

FftPlan FftPlan::c2r_1d_many(int n, int howmany, int in_dist, int out_dist, FftEffort effort) {
  require(n > 0 && howmany > 0 && in_dist >= n / 2 + 1 && out_dist >= n, "FFT sizes and strides must be positive");
  AlignedVector<cfloat> in(static_cast<size_t>(howmany) * in_dist);
  AlignedVector<float> out(static_cast<size_t>(howmany) * out_dist);
  std::lock_guard<std::mutex> lock(planner_mutex());
  ensure_threads_locked();
  fftwf_plan_with_nthreads(1);
  return FftPlan(checked(fftwf_plan_many_dft_c2r(1, &n, howmany, reinterpret_cast<fftwf_complex*>(in.data()), nullptr,
                                                 1, in_dist, out.data(), nullptr, 1, out_dist,
                                                 flags_for(effort) | FFTW_DESTROY_INPUT),
                         "c2r 1-D (many)"));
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

std::string FftPlan::description() const {
  if (!plan_) return {};
  std::lock_guard<std::mutex> lock(planner_mutex());
  char* s = fftwf_sprint_plan(plan_);
  std::string out = s ? s : "";
  std::free(s);
  return out;
}

bool c2r_2d_is_split(const FftPlan& whole, const FftPlan& columns, const FftPlan& rows) {
  if (!whole || !columns || !rows) return false;
  // (the printed form indents and breaks lines by depth: compared without white space)
  const auto squeezed = [](std::string s) {
    s.erase(std::remove_if(s.begin(), s.end(), [](unsigned char c) { return std::isspace(c) != 0; }), s.end());
    return s;
  };
  return squeezed(whole.description()) ==
         "(rdft2-rank>=2/1" + squeezed(rows.description()) + squeezed(columns.description()) + ")";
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
