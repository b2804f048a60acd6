#pragma once
// ViewParams: one view as a client asks for it (fwvr-client, the viewer, the
// tests and the benchmarks); make_view_request (client/stream_client.h) puts
// it on the wire. Plain values, no protocol or socket types, so the viewer's
// window side can hold one (client/viewer/view_source.h).

#include <cstdint>
#include <string>

#include "common/geometry.h"
#include "common/wavelet_filters.h"

namespace fwvr {

struct ViewParams {
  Vec3 direction{1, 0, 0};
  Vec3 up{0, 0, 1};
  int size = 0;                     // 0: dataset default
  double pixel = 0;                 // s, world units; 0: dataset default (the fit)
  bool fit = false;                 // s = largest extent / M, whatever `pixel` says
  int levels = 3;
  // `levels` is the most wanted: the view gets the deepest J <= levels the
  // wavelet allows at its M (the server's rule, common/wavelet_filters.h
  // max_levels; the client applies it too when it knows M, for older servers).
  bool levels_at_most = false;
  Wavelet wavelet = kDefaultWavelet;
  std::string kernel;               // "": the dataset's
  double tolerance = 0;             // NRMSE the view must meet (docs/method.md section 6); 0 = none
  int finest_level = 0;             // 0: as fine as the viewport allows
  bool interacting = false;
  int viewport_width = 0;           // 0: the hello's
  int viewport_height = 0;
  // Protocol v3 (coded views; ignored by version-1/2 servers).
  std::string coding;               // "": the server's default (embedded on v3), "raw", "embedded"
  uint64_t byte_budget = 0;         // payload bytes; 0 = none (interacting: the server's default)
  double target_psnr_db = 0;        // 0 = none
  double frame_interval_ms = 0;     // interacting: wanted time between pictures (sizes the budget)
  bool resume = true;               // tell the server what the client holds of the same view
  // Interacting, coded: the caller sends the next request before this view
  // has arrived, when StreamClient::next_view_due() says so. The request then
  // queues behind the current interacting view instead of superseding it
  // (ViewRequest.after_current), and without byte_budget it asks for the
  // bytes of a whole frame interval (the round trip is hidden, not paid).
  bool pipelined = false;
};

}  // namespace fwvr
