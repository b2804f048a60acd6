#include "server/coded_view.h"

#include <algorithm>

#include "common/coding/coded_layout.h"
#include "common/wire.h"
#include "server/band_encoder.h"

namespace fwvr {

namespace {

// The stream's identity beyond the view (server/band_encoder.h): the final
// PSNR that sets the image step. 80 dB ends the stream above the issue's
// 75 dB from the float render.
constexpr double kFinalPsnrDb = 80;

}  // namespace

CoderForm coder_form(uint32_t protocol_version) {
  return protocol_version >= kFirstSpline2PredictionVersion ? CoderForm::kV8
         : protocol_version >= kFirstHaarPredictionVersion   ? CoderForm::kV7
         : protocol_version >= kFirstFastCoderVersion        ? CoderForm::kV6
                                                             : CoderForm::kV3;
}

const std::string& coder_name(CoderForm form) {
  // kV3's name is the one its servers sent, so its stream keys are unchanged.
  static const std::string v3 = "fwvr-bitplane/2 final_psnr_db=80 lazy spatial_levels=2";
  static const std::string v6 = "fwvr-bitplane/3 final_psnr_db=80 lazy zero_block packed one_estimator spatial_levels=2";
  static const std::string v7 =
      "fwvr-bitplane/4 final_psnr_db=80 lazy zero_block packed one_estimator haar_prediction spatial_levels=2";
  static const std::string v8 =
      "fwvr-bitplane/5 final_psnr_db=80 lazy zero_block packed one_estimator haar_prediction spline2_prediction "
      "spatial_levels=2";
  return form == CoderForm::kV8 ? v8 : form == CoderForm::kV7 ? v7 : form == CoderForm::kV6 ? v6 : v3;
}

uint64_t prefix_bytes_for(uint64_t held_bytes, uint64_t byte_budget) {
  return held_bytes + byte_budget + 2 * CodingOptions{}.max_payload;
}

std::shared_ptr<const CodedStream> encode_coded_view(const ViewPlan& plan, const ViewComputation& view,
                                                     CoderForm form, uint64_t code_bytes,
                                                     const CodedBatchSink& sink) {
  CodingOptions o;
  o.final_psnr_db = kFinalPsnrDb;
  // Pinned here, not taken from CodingOptions' defaults: they are what the
  // forms' names say.
  o.lazy_refinement = true;
  o.spatial_levels = 2;
  const bool v6 = form != CoderForm::kV3;  // kV6 and later
  o.zero_block = v6;
  o.packed_refinement = v6;
  o.one_estimator = v6;
  o.haar_prediction = form == CoderForm::kV7 || form == CoderForm::kV8;
  o.spline2_prediction = form == CoderForm::kV8;
  o.finest_level = plan.finest_level;
  o.code_bytes = code_bytes;
  PacketSink packet_sink;
  size_t batched = 0, batch = 1;  // packets handed on, size of the next batch
  if (sink) {
    packet_sink = [&](const coding::CodedLayout& layout, std::span<const uint8_t> bytes,
                      std::span<const CodedPacket> packets) {
      if (packets.size() - batched < batch) return true;
      CodedBatch b;
      if (batched == 0) {
        const std::vector<uint8_t> l = coding::serialise_layout(layout);
        b.layout.assign(l.begin(), l.end());
      }
      b.offset = packets[batched].offset;
      const uint64_t end = packets.back().offset + packets.back().length;
      b.bytes.assign(reinterpret_cast<const char*>(bytes.data()) + b.offset, end - b.offset);
      b.packets.reserve(packets.size() - batched);
      for (const CodedPacket& p : packets.subspan(batched)) b.packets.push_back({p.offset, p.length, p.steps, p.psnr_db});
      batched = packets.size();
      batch = std::min(2 * batch, kMaxBatchPackets);
      return sink(std::move(b));
    };
  }
  const EncodedView v = encode_view(view.bands, *shared_filter_bank(plan.wavelet, plan.size), o, packet_sink);
  auto out = std::make_shared<CodedStream>();
  out->key = stream_key(plan, coder_name(form));
  out->coder = coder_name(form);
  const std::vector<uint8_t> layout = coding::serialise_layout(v.layout);
  out->layout.assign(layout.begin(), layout.end());
  out->bytes.assign(v.stream.begin(), v.stream.end());
  out->packets.reserve(v.packets.size());
  for (const CodedPacket& p : v.packets) out->packets.push_back({p.offset, p.length, p.steps, p.psnr_db});
  out->encode_ms = v.encode_ms;
  out->complete = v.complete;
  out->code_bytes = v.complete ? 0 : code_bytes;
  return out;
}

}  // namespace fwvr
