#include "common/wire.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/message_lite.h>
#include <google/protobuf/util/delimited_message_util.h>

namespace fwvr {

std::string encode_frame(const google::protobuf::MessageLite& message, size_t max_frame_bytes) {
  const size_t body = message.ByteSizeLong();
  const size_t total = frame_size(body);
  if (total > max_frame_bytes) {
    throw ProtocolError(v1::ERROR_FRAME_TOO_LARGE,
                        "frame of " + std::to_string(total) + " bytes exceeds the limit of " +
                            std::to_string(max_frame_bytes),
                        true);
  }
  std::string out;
  out.reserve(total);
  {
    google::protobuf::io::StringOutputStream stream(&out);
    if (!google::protobuf::util::SerializeDelimitedToZeroCopyStream(message, &stream)) {
      throw ProtocolError(v1::ERROR_INTERNAL, "message serialisation failed", true);
    }
  }
  return out;
}

size_t frame_size(size_t body_bytes) {
  return body_bytes + google::protobuf::io::CodedOutputStream::VarintSize64(body_bytes);
}

bool FramePrefixDecoder::feed(uint8_t byte) {
  if (done_) reset();
  if (bytes_ >= kMaxPrefixBytes) {
    throw ProtocolError(v1::ERROR_BAD_FRAME, "frame length prefix longer than 5 bytes", true);
  }
  value_ |= static_cast<uint64_t>(byte & 0x7f) << (7 * bytes_);
  ++bytes_;
  // Refuse as soon as the bits seen so far exceed the maximum: later bytes
  // can only add to the value.
  if (value_ > max_) {
    throw ProtocolError(v1::ERROR_FRAME_TOO_LARGE,
                        "frame length " + std::string((byte & 0x80) ? ">= " : "") +
                            std::to_string(value_) + " exceeds the limit of " + std::to_string(max_) +
                            " bytes",
                        true);
  }
  if (byte & 0x80) return false;
  done_ = true;
  return true;
}

void parse_frame_body(const void* data, size_t size, google::protobuf::MessageLite& message) {
  message.Clear();
  if (size > static_cast<size_t>(INT32_MAX) ||
      !message.ParseFromArray(data, static_cast<int>(size))) {
    throw ProtocolError(v1::ERROR_BAD_FRAME,
                        "frame of " + std::to_string(size) + " bytes is not a valid " +
                            message.GetTypeName(),
                        true);
  }
}

void FrameDecoder::feed(const void* data, size_t size) {
  const auto* p = static_cast<const uint8_t*>(data);
  const uint8_t* end = p + size;
  while (p < end) {
    if (!have_length_) {
      if (prefix_.feed(*p++)) {
        length_ = prefix_.length();
        prefix_.reset();
        have_length_ = true;
        body_.clear();
        body_.reserve(length_);
        prefix_bytes_ = static_cast<int>(frame_size(length_) - length_);
      }
    } else {
      const size_t take = std::min(static_cast<size_t>(end - p), length_ - body_.size());
      body_.append(reinterpret_cast<const char*>(p), take);
      p += take;
    }
    if (have_length_ && body_.size() == length_) {
      ready_.emplace_back(std::move(body_), length_ + prefix_bytes_);
      body_ = std::string();
      have_length_ = false;
    }
  }
}

bool FrameDecoder::next(google::protobuf::MessageLite& message, size_t* frame_bytes) {
  if (ready_.empty()) return false;
  auto [body, bytes] = std::move(ready_.front());
  ready_.pop_front();
  parse_frame_body(body.data(), body.size(), message);
  if (frame_bytes) *frame_bytes = bytes;
  return true;
}

bool valid_dataset_name(std::string_view name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '.' || c == '-';
    if (!ok) return false;
  }
  return name.find("..") == std::string_view::npos && name != ".";
}

void check_dataset_name(std::string_view name) {
  if (!valid_dataset_name(name)) {
    std::string shown(name.substr(0, 80));
    for (char& c : shown) {
      if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7e) c = '?';
    }
    throw ProtocolError(v1::ERROR_BAD_NAME,
                        "dataset name '" + shown +
                            "' is not a name: expected [A-Za-z0-9_.-]{1,64} without '..'",
                        false);
  }
}

std::string pack_int16_le(const std::vector<int16_t>& values) {
  std::string out(values.size() * 2, '\0');
  for (size_t i = 0; i < values.size(); ++i) {
    const auto u = static_cast<uint16_t>(values[i]);
    out[2 * i] = static_cast<char>(u & 0xff);
    out[2 * i + 1] = static_cast<char>(u >> 8);
  }
  return out;
}

std::vector<int16_t> unpack_int16_le(std::string_view bytes, size_t expected_count) {
  if (bytes.size() != 2 * expected_count) {
    throw ProtocolError(v1::ERROR_BAD_FRAME,
                        "band payload has " + std::to_string(bytes.size()) + " bytes, expected " +
                            std::to_string(2 * expected_count),
                        true);
  }
  std::vector<int16_t> out(expected_count);
  const auto* p = reinterpret_cast<const uint8_t*>(bytes.data());
  for (size_t i = 0; i < expected_count; ++i) {
    out[i] = static_cast<int16_t>(static_cast<uint16_t>(p[2 * i] | (p[2 * i + 1] << 8)));
  }
  return out;
}

size_t band_payload_bytes(int size) {
  return size_t{4} * static_cast<size_t>(size) * static_cast<size_t>(size / 2 + 1);
}

size_t band_frame_bytes_bound(int size) { return band_payload_bytes(size) + kBandFrameOverheadBytes; }

size_t band_queue_bytes_bound(int size, size_t chunk_bytes) {
  const size_t payload = band_payload_bytes(size);
  return payload + kBandFrameOverheadBytes * chunk_count(payload, chunk_bytes);
}

v1::BandKind to_wire(BandKind kind) { return static_cast<v1::BandKind>(static_cast<int>(kind)); }

BandKind from_wire(v1::BandKind kind) { return static_cast<BandKind>(static_cast<int>(kind)); }

void to_wire(const Vec3& v, v1::Vec3* out) {
  out->set_x(v.x);
  out->set_y(v.y);
  out->set_z(v.z);
}

Vec3 from_wire(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

namespace {

// The one place the fields of a Band message are written (whole band or chunk).
void set_band_fields(const QuantisedBand& band, uint64_t request_id, uint32_t index, v1::Band& out) {
  out.set_request_id(request_id);
  out.set_level(static_cast<uint32_t>(band.level));
  out.set_kind(to_wire(band.kind));
  out.set_size(static_cast<uint32_t>(band.size));
  out.set_scale(band.scale);
  out.set_index(index);
}

// What is wrong with a received band's level, kind, size or scale ("" when
// nothing): the one check of these fields on the client.
std::string band_fields_error(const v1::Band& m, int max_size) {
  if (m.size() < 2 || m.size() % 2 != 0 || m.size() > static_cast<uint32_t>(max_size)) {
    return "size " + std::to_string(m.size());
  }
  if (m.kind() < v1::BAND_APPROXIMATION || m.kind() > v1::BAND_DETAIL3) return "kind " + std::to_string(m.kind());
  if (m.level() > 30) return "level " + std::to_string(m.level());
  if (!std::isfinite(m.scale()) || m.scale() < 0) return "scale";
  return {};
}

// A band from checked fields, a scale and the whole payload (its length is
// checked by unpack_int16_le).
QuantisedBand band_of_fields(const v1::Band& m, float scale, std::string_view payload) {
  QuantisedBand band;
  band.level = static_cast<int>(m.level());
  band.kind = from_wire(m.kind());
  band.size = static_cast<int>(m.size());
  band.scale = scale;
  band.values = unpack_int16_le(payload, band_payload_bytes(band.size) / 2);
  return band;
}

}  // namespace

void band_to_message(const QuantisedBand& band, uint64_t request_id, uint32_t index, v1::Band& out) {
  out.Clear();
  set_band_fields(band, request_id, index, out);
  out.set_payload(pack_int16_le(band.values));
}

QuantisedBand band_from_message(const v1::Band& message, int max_size) {
  const std::string error = band_fields_error(message, max_size);
  if (!error.empty()) throw ProtocolError(v1::ERROR_BAD_FRAME, "bad band: " + error, true, 0);
  return band_of_fields(message, message.scale(), message.payload());
}

size_t chunk_count(size_t payload_bytes, size_t chunk_bytes) {
  if (chunk_bytes == 0 || payload_bytes == 0) return 1;
  return (payload_bytes + chunk_bytes - 1) / chunk_bytes;
}

std::vector<v1::Band> band_to_chunks(const QuantisedBand& band, uint64_t request_id, uint32_t index,
                                     size_t chunk_bytes) {
  const std::string payload = pack_int16_le(band.values);
  const size_t n = chunk_count(payload.size(), chunk_bytes);
  const size_t step = chunk_bytes == 0 ? payload.size() : chunk_bytes;
  std::vector<v1::Band> out(n);
  for (size_t i = 0; i < n; ++i) {
    v1::Band& m = out[i];
    set_band_fields(band, request_id, index, m);
    const size_t offset = i * step;
    m.set_chunk_offset(offset);
    m.set_band_bytes(payload.size());
    m.set_payload(payload.substr(offset, std::min(step, payload.size() - offset)));
  }
  return out;
}

void BandAssembler::reset(const v1::ViewHeader& header) {
  clear();
  slots_.assign(header.bands().begin(), header.bands().end());
  done_.assign(slots_.size(), false);
  max_size_ = static_cast<int>(std::min<uint32_t>(header.size(), 1u << 16));
}

void BandAssembler::clear() {
  slots_.clear();
  done_.clear();
  have_partial_ = false;
  total_ = 0;
  payload_ = std::string();
}

std::optional<QuantisedBand> BandAssembler::add(const v1::Band& m) {
  const auto bad = [&](const std::string& what) {
    return ProtocolError(v1::ERROR_BAD_FRAME, "bad band chunk (band " + std::to_string(m.index()) + "): " + what,
                         true, m.request_id());
  };
  const uint32_t index = m.index();
  if (index >= slots_.size()) throw bad("index outside the view header's " + std::to_string(slots_.size()) + " bands");
  const v1::BandRef& slot = slots_[index];
  if (slot.level() != m.level() || slot.kind() != m.kind() || slot.size() != m.size()) {
    throw bad("level, kind or size does not match the view header");
  }
  if (const std::string error = band_fields_error(m, max_size_); !error.empty()) throw bad(error);
  if (done_[index]) throw bad("repeated (the band is already complete)");
  const uint64_t expected = band_payload_bytes(static_cast<int>(m.size()));
  const uint64_t total = m.band_bytes() == 0 ? m.payload().size() : m.band_bytes();
  if (total != expected) {
    throw bad("band of " + std::to_string(total) + " payload bytes, expected " + std::to_string(expected));
  }
  if (have_partial_ && index != index_) {
    throw bad("begins while band " + std::to_string(index_) + " is incomplete (" + std::to_string(payload_.size()) +
              " of " + std::to_string(total_) + " bytes): chunks missing");
  }
  const uint64_t have = have_partial_ ? payload_.size() : 0;
  if (m.chunk_offset() != have) {
    throw bad("chunk at offset " + std::to_string(m.chunk_offset()) + ", expected " + std::to_string(have) +
              (m.chunk_offset() < have ? " (overlapping or repeated chunk)" : " (chunk missing or out of order)"));
  }
  if (m.payload().empty()) throw bad("empty chunk at offset " + std::to_string(have));
  if (m.payload().size() > total - have) {
    throw bad("chunk of " + std::to_string(m.payload().size()) + " bytes at offset " + std::to_string(have) +
              " runs past the band's " + std::to_string(total) + " bytes");
  }
  if (have_partial_ && m.scale() != scale_) throw bad("scale differs from the band's first chunk");

  if (m.payload().size() == total) {  // the whole band in one message
    have_partial_ = false;
    done_[index] = true;
    return band_of_fields(m, m.scale(), m.payload());
  }
  if (!have_partial_) {
    have_partial_ = true;
    index_ = index;
    total_ = total;
    scale_ = m.scale();
    payload_.clear();
  }
  payload_.append(m.payload());
  if (payload_.size() < total_) return std::nullopt;
  QuantisedBand band = band_of_fields(m, scale_, payload_);
  payload_ = std::string();
  have_partial_ = false;
  done_[index] = true;
  return band;
}

}  // namespace fwvr
