#pragma once
// Wavelet splatting (WS), the object-order baseline of the paper's section V
// (Lippert & Gross; docs/method.md section 5).
//
// Design. Preprocessing is a 3-D discrete wavelet transform of depth J of the
// volume (separable, non-standard / Mallat: per level the approximation is
// split into 8 subbands, the LLL band is split again). Every subband of every
// level is kept as a 1-D sequence of (value, position) pairs with the zero
// coefficients dropped (the paper: position as a 4-byte integer). Per view,
// the footprints (line integrals along d) of the 8 separable 3-D basis
// functions of level J are computed analytically, by sampling their 3-D
// Fourier transforms on the view's slice plane and one inverse FFT each; the
// footprints of the finer levels are the same tables read with a stride
// (rescaling). Every stored coefficient then adds its scaled, translated
// footprint into the image: the footprint's centre is the basis function's
// centre projected on the view plane, and the table is read bilinearly at
// the exact pixel offsets. Stage 0 splats the level-J approximation, stage s
// adds the 7 detail subbands of level J - s + 1 (coarse to fine), as FWVR
// refines. Cost: O(number of non-zero coefficients x footprint pixels) per
// view, data dependent, against FWVR's O(M^2 log M).
//
// Conventions.
// * 1-D transform (common/wavelet_filters.h taps; h, g synthesis, h~, g~
//   analysis): a_{j+1}[n] = sum_m h~[m] a_j[2n + m], d_{j+1}[n] = sum_m g~[m]
//   a_j[2n + m]; synthesis a_j[n] = sum_k a_{j+1}[k] h[n - 2k] + d_{j+1}[k] g[n - 2k].
//   Zero extension: a_0 is zero outside [0, N); every level keeps all
//   coefficients its zero-extended input reaches (an expansive transform:
//   level j's global index range is [ceil((lo - m1)/2), floor((hi - m0)/2)]
//   for input range [lo, hi] and filter taps m in [m0, m1]), so analysis
//   followed by synthesis is the identity up to the duals' truncation.
// * Continuous model: with t_i = x_i / s_i + N_i / 2 the continuous voxel
//   index (voxel n at t = n), the volume is f(x) = sum_n a_0[n] prod_i phi(t_i - n_i + o),
//   o = centre of phi's support (Haar box [0, 1]: o = 1/2, so the box of voxel
//   n is [n - 1/2, n + 1/2]; spline2 hat N_2 on [-1, 1]: o = 0, f is the
//   trilinear interpolant of the voxels). Level j basis functions, per axis:
//     phi_{j,k}(t) = 2^{-j/2} phi(2^{-j} (t + o) - k),  psi_{j,k} likewise,
//   phi(y) = sqrt2 sum_m h[m] phi(2y - m), psi(y) = sqrt2 sum_m g[m] phi(2y - m),
//   so f = sum_k a_J[k] Phi_{J,k} + sum_{j, b} sum_k d_{j,b}[k] Psi_{j,b,k} exactly.
//   Centre of a level-j function in t: 2^j (k + c) - o with c = o for phi and
//   c = centre of psi's support (Haar [0, 1]: 1/2; spline2 [-1, 2]: 1/2).
// * Subband b in 0..7: bit 0 set = high-pass (psi) along x, bit 1 along y,
//   bit 2 along z; b = 0 is the approximation.
// * Geometry (common/geometry.h): pixel (c, r) of the M x M image with pixel
//   size s is the line integral through (c - M/2) s u + (r - M/2) s v; a
//   coefficient whose centre is at world p puts its footprint's centre at
//   pixel (p.u / s + M/2, p.v / s + M/2). Values are density x world length,
//   so WS images compare pixel by pixel with FVR and the analytic projection.
//
// Footprints. For the level-J prototype centred at 0 (world units, without
// the 2^{-3J/2} normalisation), b(x) = prod_i beta_i(x_i / (2^J s_i)) with
// beta the centred phi or psi, the 3-D FT (cycles per world unit) is
//   b^(w) = prod_i 2^J s_i beta^_i(2^J s_i w_i),
//   beta^(xi) = phi^(xi) e^{2 pi i o xi}  (centred phi)  or
//   beta^(xi) = 2^{-1/2} G(xi/2) phi^(xi/2) e^{2 pi i c xi}  (centred psi),
//   G(nu) = sum_m g[m] e^{-2 pi i m nu} the synthesis filter's symbol,
//   phi^(xi) = e^{-i pi xi} sinc(xi) (Haar box [0, 1]) or sinc^2(xi) (hat N_2),
// and by the projection-slice theorem the footprint is
//   T(q1, q2) = int int b^(w1 u + w2 v) e^{2 pi i (w1 q1 + w2 q2)} dw1 dw2,
// sampled as an L x L inverse DFT with spacing delta (world units):
//   T[n] = (L delta)^{-2} sum_{k in [-L/2, L/2)^2} b^((k1 u + k2 v) / (L delta)) e^{2 pi i k.n / L}.
// delta = 2^{J-1} s / oversample, so the finest detail level (j = 1) reads the
// table at `oversample` samples per pixel; L is the first power of two above
// the projected support plus a guard band. Entries outside the projected
// bounding box of the support (Gibbs ringing of the band limit) are zeroed.
// Level j footprint: F_j(q) = 2^{-3j/2} 2^{-(J-j)} T(2^{J-j} q), i.e. the
// table read with stride 2^{J-j} (the paper: scaling and downsampling).
//
// Memory: 8 bytes per stored coefficient (float value + int32 position).

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "common/geometry.h"
#include "common/image.h"
#include "server/volume.h"
#include "common/wavelet_filters.h"

namespace fwvr {

struct WaveletSplattingOptions {
  Wavelet wavelet = Wavelet::kHaar;  // kHaar or kSpline2 (cdf97 has no closed-form phi^: refused)
  int levels = 2;                    // J >= 1
  int dual_taps = 41;                // spline2's analysis filters truncated to this many taps (odd)
  int oversample = 8;                // footprint samples per pixel at level 1; power of two, raised to 2^{J-1}
  // Not in the paper: multiply the sampled FT by the Lanczos sigma factors
  // sinc(2 k1 / L) sinc(2 k2 / L). Damps the Gibbs ringing of footprints with
  // jumps (Haar, axis-aligned views: phantom NRMSE 4 % -> 0.7 %) at the cost
  // of a ~2-sample blur of the table. Off = the paper's plain analytic slice.
  bool lanczos = false;
  double zero_tolerance = 0;         // drop |coefficient| <= this (density units); 0: exact zeros only
  int threads = 0;                   // preprocessing and splatting; 0 = default_thread_count()
};

// One dense 3-D array of a subband: element (i, j, k) is global index
// (origin + (i, j, k)) of its level, data x fastest.
struct DwtGrid {
  std::array<int, 3> origin{0, 0, 0};
  std::array<int, 3> dims{0, 0, 0};
  std::vector<float> data;
  size_t count() const { return static_cast<size_t>(dims[0]) * dims[1] * dims[2]; }
};

// Dense result of the 3-D DWT: details[j - 1][b - 1] is subband b (1..7) of
// level j; approximation is subband 0 of level J.
struct DwtPyramid {
  Wavelet wavelet = Wavelet::kHaar;
  int levels = 0;
  int dual_taps = 41;
  std::array<int, 3> volume_dims{0, 0, 0};
  DwtGrid approximation;
  std::vector<std::array<DwtGrid, 7>> details;
};

// 3-D DWT of depth `levels` with zero extension (see above); spline2's duals
// truncated to dual_taps taps. Throws fwvr::Error for levels < 1, an empty
// volume or an unsupported wavelet.
DwtPyramid wavelet_decompose_3d(const Volume& volume, Wavelet wavelet, int levels,
                                int dual_taps = 41, int threads = 0);

// Inverse of wavelet_decompose_3d with the exact synthesis filters, cropped to
// the volume's grid (x fastest, volume_dims).
std::vector<float> wavelet_reconstruct_3d(const DwtPyramid& pyramid, int threads = 0);

// One stored coefficient: position is the linear index in its subband's grid,
// i + dims_x (j + dims_y k).
struct SparseCoefficient {
  float value;
  std::int32_t position;
};

struct SparseSubband {
  int level = 0;  // j, 1..J
  int band = 0;   // 0..7 (bit 0: psi along x, bit 1: y, bit 2: z)
  std::array<int, 3> origin{0, 0, 0};
  std::array<int, 3> dims{0, 0, 0};
  std::vector<SparseCoefficient> coefficients;
};

// The 8 level-J prototype footprints of one view (see "Footprints" above).
struct FootprintTables {
  int size = 0;           // L (table is L x L, row = v, column = u, centre at (L/2, L/2))
  double spacing = 0;     // delta, world units per table sample at level J
  int levels = 0;         // J
  std::array<std::vector<float>, 8> table;            // T_b, row-major, L*L
  std::array<std::array<double, 2>, 8> half_extent{};  // support half-widths along u, v (world, level J)
  float at(int band, double q1, double q2) const;      // bilinear T_b at world offset (q1, q2), 0 outside
};

struct SplatStage {
  int level = 0;                  // J for the approximation (stage 0), then the detail level
  bool approximation = false;
  size_t coefficients = 0;        // splatted in this stage
  double ms = 0;                  // splatting time of this stage
  Image image;                    // cumulative picture after this stage
};

struct SplatResult {
  double footprint_ms = 0;        // the 8 prototype footprints (FT sampling + inverse FFTs)
  std::vector<SplatStage> stages; // J + 1 stages: approximation, then details J..1
  const Image& image() const { return stages.back().image; }
};

// Preprocessed volume + per-view renderer. Read-only after construction; render
// may be called from several threads.
class WaveletSplatter {
 public:
  // Runs the 3-D DWT and builds the sparse sequences. Throws fwvr::Error for bad options.
  WaveletSplatter(const Volume& volume, const WaveletSplattingOptions& options);

  const WaveletSplattingOptions& options() const { return options_; }
  // Render order: the approximation first, then bands 1..7 of level J, ..., of level 1.
  const std::vector<SparseSubband>& subbands() const { return subbands_; }
  size_t nonzero_count() const;      // stored coefficients, all subbands
  size_t dense_count() const;        // coefficients of the (expansive) transform incl. zeros
  size_t memory_bytes() const;       // 8 bytes per stored coefficient
  double preprocessing_ms() const { return preprocessing_ms_; }

  // The 8 prototype footprints for a view with pixel size `pixel` (world units).
  FootprintTables footprints(const ViewBasis& basis, double pixel) const;

  // Progressive render of an M x M image (M = size, even) with pixel size
  // `pixel`. threads: 0 = options().threads. Throws fwvr::Error for a bad size or pixel.
  SplatResult render(const ViewBasis& basis, int size, double pixel, int threads = -1) const;

 private:
  WaveletSplattingOptions options_;
  std::array<int, 3> dims_{};
  std::array<double, 3> spacing_{};
  std::vector<SparseSubband> subbands_;
  double preprocessing_ms_ = 0;
};

}  // namespace fwvr
