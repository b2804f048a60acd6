#include "client/stage_log.h"

#include <cmath>

namespace fwvr {

nlohmann::ordered_json stage_log_entry(int view, const StageEvent& e, const std::string& image_path) {
  // Times rounded as the log has always printed them (3 decimals; PSNR 2).
  const auto round_to = [](double v, double scale) { return std::round(v * scale) / scale; };
  return nlohmann::ordered_json{{"view", view},
                        {"request_id", e.request_id},
                        {"stage", e.stage},
                        {"level", e.level},
                        {"bytes", e.bytes_received},
                        {"ms_since_request", round_to(e.ms_since_request, 1e3)},
                        {"reconstruction_ms", round_to(e.reconstruction_ms, 1e3)},
                        {"c2r_ms", round_to(e.c2r_ms, 1e3)},
                        {"last", e.last},
                        {"coded", e.coded},
                        {"stream_bytes", e.stream_bytes},
                        {"psnr_db", round_to(e.psnr_db, 1e2)},
                        {"packets", e.packets},
                        {"image", image_path}};
}

std::string stage_log_line(int view, const StageEvent& event, const std::string& image_path) {
  return stage_log_entry(view, event, image_path)
      .dump(-1, ' ', /*ensure_ascii=*/false, nlohmann::ordered_json::error_handler_t::replace);
}

}  // namespace fwvr
