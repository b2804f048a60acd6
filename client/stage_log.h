#pragma once
// The headless client's JSON-lines log (fwvr-client --log): one object per
// refinement stage, written by nlohmann-json so every string (the image path
// above all: quotes, backslashes, control characters, non-ASCII) is escaped
// as JSON requires. Fields and units:
//   view             index in the orbit (0-based)
//   request_id       the view request's id
//   stage            0 = the approximation, then one per refinement (the
//                    numbering of fwvr-render --stages, the viewer's HUD and
//                    every saved file name)
//   level            finest wavelet level included (J + 1: approximation only)
//   bytes            frames of this view received so far (prefixes included)
//   ms_since_request request sent -> this stage's last band received (ms)
//   reconstruction_ms, c2r_ms   client work for this stage (ms)
//   last             no more bands follow for this view
//   coded, stream_bytes, psnr_db, packets   protocol v3 coded views
//   image            the stage image written ("" when none)

#include <nlohmann/json.hpp>

#include <string>

#include "client/stream_client.h"

namespace fwvr {

nlohmann::ordered_json stage_log_entry(int view, const StageEvent& event, const std::string& image_path);

// One log line without the newline. Invalid UTF-8 in a string (a file name
// is bytes on Linux) is replaced by U+FFFD rather than refused; valid UTF-8
// is written as it is (not as \u escapes).
std::string stage_log_line(int view, const StageEvent& event, const std::string& image_path);

}  // namespace fwvr
