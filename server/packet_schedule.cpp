#include "server/packet_schedule.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "common/wire.h"

namespace fwvr {

PacketRange select_packets(const std::vector<PacketInfo>& packets, uint64_t held_bytes, uint64_t byte_budget,
                           double target_psnr_db) {
  PacketRange r;
  const uint64_t total = packets.empty() ? 0 : packets.back().offset + packets.back().size;
  held_bytes = std::min(held_bytes, total);
  size_t i = 0;
  while (i < packets.size() && packets[i].offset + packets[i].size <= held_bytes) ++i;
  r.first = r.end = i;
  r.resume_offset = r.stop_offset = i < packets.size() ? packets[i].offset : total;
  if (i == packets.size()) return r;  // everything held: STOP_END
  if (target_psnr_db > 0 && i > 0 && packets[i - 1].psnr_db >= target_psnr_db) {
    r.stop = v1::STOP_TARGET;
    return r;
  }
  uint64_t sent = 0;
  for (; i < packets.size(); ++i) {
    if (byte_budget > 0 && i > r.first && sent + packets[i].size > byte_budget) {
      r.stop = v1::STOP_BUDGET;
      break;
    }
    sent += packets[i].size;
    r.end = i + 1;
    r.stop_offset = packets[i].offset + packets[i].size;
    if (target_psnr_db > 0 && packets[i].psnr_db >= target_psnr_db) {
      r.stop = r.end == packets.size() ? v1::STOP_END : v1::STOP_TARGET;
      break;
    }
  }
  return r;
}

uint64_t interacting_budget(const v1::ViewRequest& request, uint64_t server_default) {
  const double rate = request.link_bytes_per_second();
  const double interval = request.frame_interval_ms();
  if (!(rate > 0) || !(interval > 0)) return server_default;
  const double rtt = std::max(0.0, request.round_trip_ms());
  const double ms = std::max(interval - rtt, interval / 2);
  return static_cast<uint64_t>(std::clamp(rate * ms / 1000, 256.0, 1e12));
}

void check_rate_fields(const v1::ViewRequest& request) {
  const auto bad = [&](const char* what) {
    return ProtocolError(v1::ERROR_BAD_REQUEST, std::string(what) + " must be finite and >= 0", false,
                         request.request_id());
  };
  const auto ok = [](double x) { return std::isfinite(x) && x >= 0 && x <= 1e12; };
  if (!ok(request.link_bytes_per_second())) throw bad("link_bytes_per_second");
  if (!ok(request.frame_interval_ms())) throw bad("frame_interval_ms");
  if (!ok(request.round_trip_ms())) throw bad("round_trip_ms");
  if (!ok(request.target_psnr_db()) || request.target_psnr_db() > 200) {
    throw ProtocolError(v1::ERROR_BAD_REQUEST, "target_psnr_db must be in [0, 200]", false, request.request_id());
  }
}

namespace {

class Fnv1a {
 public:
  void bytes(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h_ = (h_ ^ p[i]) * 0x100000001b3ull;
  }
  void text(const std::string& s) {
    u64(s.size());
    bytes(s.data(), s.size());
  }
  void u64(uint64_t x) { bytes(&x, sizeof x); }
  void f64(double x) {
    uint64_t b = 0;
    std::memcpy(&b, &x, sizeof b);
    u64(b);
  }
  uint64_t value() const { return h_; }

 private:
  uint64_t h_ = 0xcbf29ce484222325ull;
};

}  // namespace

uint64_t stream_key(const ViewPlan& plan, const std::string& coder) {
  Fnv1a h;
  h.text(coder);
  const Dataset& d = *plan.dataset;
  h.text(d.name);
  for (int i = 0; i < 3; ++i) {
    h.u64(static_cast<uint64_t>(d.dims[i]));
    h.f64(d.spacing[i]);
  }
  h.f64(d.value_min);
  h.f64(d.value_max);
  for (const Vec3& v : {plan.basis.d, plan.basis.u, plan.basis.v}) {
    h.f64(v.x);
    h.f64(v.y);
    h.f64(v.z);
  }
  h.f64(plan.pixel);
  h.u64(static_cast<uint64_t>(plan.size));
  h.u64(static_cast<uint64_t>(plan.levels));
  h.u64(static_cast<uint64_t>(plan.finest_level));
  h.text(wavelet_name(plan.wavelet));
  h.text(kernel_name(plan.kernel));
  return h.value();
}

}  // namespace fwvr
