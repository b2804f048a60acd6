#pragma once
// Quantisers (server side): HalfSpectrum band -> QuantisedBand (the
// uncoded stream; common/quantised_band.h for the format and its error
// bound), and the coded stream's row kernels below.

#include <cstdint>

#include "common/half_spectrum.h"
#include "common/quantised_band.h"

namespace fwvr {

// Throws fwvr::Error for an empty band, level < 1, an invalid kind, or a
// non-finite component (a scale could not represent it).
QuantisedBand quantise_band(const HalfSpectrum& band, int level, BandKind kind);

// The coded stream's deadzone quantiser (server/band_encoder.cpp), one block
// row of a band at a time, straight into the bit-plane coder's arrays.
// For column i of the row:
//   u = double(float(c[i] * c_scale)) * inv    (inv = 1 / step)
//   absu[i] = |u|, mag[i] = q = floor(|u|), top[i] = bit_width(q)
//   (q = 0, top = 0 where |u| >= max_u or u is NaN, and ok is cleared),
//   flags[i] = coding::kNeg where u < 0, 0 elsewhere (the whole flag: the
//   encoder's reused coder state relies on the quantiser to clear its flags),
//   e += sum_i |u|^2, returns the OR of the q (its bit width is the row's top plane).
// The error sum's order is fixed so that every kernel and CPU gives the same
// double (it labels the packets' PSNRs, which go on the wire): a row of 8
// sums the even and the odd columns apart, in column order from 0, then adds
// the odd sum to the even one (the SSE lanes' order); a shorter row
// (quantise_row_short, 4 x 4 bands) sums in column order. This holds only
// without FMA contraction of e += a * a (GCC's default -ffp-contract=fast
// fuses it wherever the target has FMA: x86-64-v3, or an AVX-512 target
// attribute, which implies FMA and changed the short rows' last bits), so
// server/CMakeLists.txt builds quantiser.cpp with -ffp-contract=off.
enum class RowKernel { kScalar, kSse41, kAvx2 };

using QuantiseRow8 = uint32_t (*)(const float* c, float c_scale, double inv, double max_u, double* absu, uint32_t* mag,
                                  uint8_t* top, uint16_t* flags, double& e, bool& ok);

// The kernel for 8 columns, nullptr where this build or CPU lacks it.
QuantiseRow8 quantise_row8_kernel(RowKernel kernel);
// The fastest kernel this build and CPU run (AVX2 picked at run time).
RowKernel best_row_kernel();
// n < 8 columns (scalar).
uint32_t quantise_row_short(const float* c, int n, float c_scale, double inv, double max_u, double* absu,
                            uint32_t* mag, uint8_t* top, uint16_t* flags, double& e, bool& ok);

// A band row of n columns into the coder's block-major arrays, one call a
// row (the per-block call and set-up were 1.5 % of an encode): the blocks of
// 8 columns with the kernel, a last shorter one (n % 8) with
// quantise_row_short; block k's absu, mag and top at + k * block_stride,
// its flags at flags + 8 k. For each block in turn: error += its sum (the
// order above, then the blocks' order), block_top[k] = max(block_top[k],
// bit_width(OR of its q)). Returns the OR of all q.
using QuantiseRow = uint32_t (*)(const float* c, int n, float c_scale, double inv, double max_u, size_t block_stride,
                                 double* absu, uint32_t* mag, uint8_t* top, uint16_t* flags, uint8_t* block_top,
                                 double& error, bool& ok);
QuantiseRow quantise_row_kernel(RowKernel kernel);  // nullptr as quantise_row8_kernel

}  // namespace fwvr
