#pragma once
// ViewPlan: a client's ViewRequest checked against a dataset and the server's
// limits, with every default resolved and the list of bands to send, in
// order; and the compute of one view (slice + FWD) for the worker pool.
//
// Band order (stream_order, common/wavelet_bands.h): A_J, then D1, D2, D3 of
// level J, of level J - 1, ..., down to the finest level sent, j_f:
//   * interacting: no details (j_f = J + 1);
//   * viewport rule: with V = max(viewport width, height) > 0 pixels, the
//     details of level j, which take the picture from the level-j grid
//     (M / 2^j samples across) to the level-(j-1) grid (M / 2^(j-1)), are
//     sent only while the level-j grid is coarser than the viewport,
//       M / 2^j < V   (integers: M < V * 2^j).
//     So the last picture is the coarsest level grid with at least V samples
//     across (M itself when M <= V). V = 0: no limit;
//   * the request's finest_level f (0 = 1): j_f = max(f, viewport rule).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "common/geometry.h"
#include "common/wavelet_bands.h"
#include "common/wavelet_filters.h"
#include "proto/fwvr.pb.h"
#include "server/dataset_registry.h"
#include "server/interpolation_kernel.h"
#include "server/spectrum.h"

namespace fwvr {

struct ViewLimits {
  int max_image_size = 2048;      // M
  int max_levels = 8;             // J
  // Send-queue bytes a band may take (band_queue_bytes_bound, common/wire.h)
  // in frames of band_chunk_bytes payload bytes (0: whole bands); 0: no limit.
  size_t max_band_queue_bytes = 0;
  size_t band_chunk_bytes = 0;
};

struct ViewPlan {
  uint64_t request_id = 0;
  const Dataset* dataset = nullptr;
  ViewBasis basis;
  int size = 0;         // M
  double pixel = 0;     // s
  int levels = 0;       // J
  Wavelet wavelet = kDefaultWavelet;
  KernelSpec kernel;
  std::optional<SliceKernel> slice_kernel;  // `kernel` as the dataset's spectrum checked and resolved it
  double predicted_error = 0;  // of `kernel` on the dataset's spectrum (server/method_choice.h)
  bool interacting = false;
  int finest_level = 1; // finest detail level sent; J + 1 = none
  std::vector<BandSlot> bands;
};

// Finest detail level worth sending for an M-pixel image on a V-pixel
// viewport (rule above, without the interacting and finest_level parts):
// the smallest j >= 1 with M < V 2^j; 1 when V == 0.
int finest_level_for_viewport(int image_size, int viewport_pixels);

// Checks and resolves a request. `viewport_pixels` is max(width, height) of
// the viewport in force (0 = unknown). Throws ProtocolError(BAD_REQUEST, not
// fatal, with the request id) naming the field at fault.
ViewPlan plan_view(const v1::ViewRequest& request, const Dataset& dataset, int viewport_pixels,
                   const ViewLimits& limits);

// Slice extraction and decomposition of a planned view. `threads` as
// extract_slice. Times in milliseconds.
struct ViewComputation {
  WaveletBands bands;
  double slice_ms = 0;
  double fwd_ms = 0;
};
ViewComputation compute_view(const ViewPlan& plan, int threads);

}  // namespace fwvr
