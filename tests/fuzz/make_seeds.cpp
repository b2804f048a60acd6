// Writes the seed corpus of the fuzz harnesses (tests/fuzz/corpus/<harness>/):
// real, valid inputs made with the project's own encoders, so the fuzzers
// start from the inside of each format instead of guessing its magic.
//   frame_decoder  client streams (hello, list, open, view, cancel) and server
//                  streams (ServerHello, a raw ViewHeader and the chunks of
//                  its real bands), each with a few feed() chunk sizes;
//   session        client streams as the headless client sends them: raw and
//                  coded views, supersede, cancel, versions 1 and 3;
//   coded_payload  layouts and streams of real coded views (phantom, M = 16
//                  to 64, three wavelets, J <= 2 as each allows), cut after their first, third and
//                  last packet;
//   volume_nrrd, volume_nifti, volume_mha  small valid files (4 x 3 x 2,
//                  int16 / float32; NRRD raw and gzip, MetaImage raw and
//                  zlib-compressed).
// Usage: fwvr-fuzz-seeds OUTDIR (scripts/fuzz.sh --seeds). Deterministic:
// the same build writes the same bytes.

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "client/band_decoder.h"
#include "common/coding/coded_layout.h"
#include "common/wire.h"
#include "proto/fwvr.pb.h"
#include "server/coded_view.h"
#include "server/dataset_registry.h"
#include "server/phantom.h"
#include "server/quantiser.h"
#include "server/view_plan.h"
#include "server/volume_io.h"

namespace fs = std::filesystem;
using namespace fwvr;

namespace {

fs::path g_out;

std::vector<fs::path> g_volume_seeds;

void put(const std::string& harness, const std::string& name, const std::string& bytes) {
  const fs::path dir = g_out / harness;
  fs::create_directories(dir);
  std::ofstream out(dir / name, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw Error("cannot write " + (dir / name).string());
  if (harness.starts_with("volume_")) g_volume_seeds.push_back(dir / name);
}

std::string frame(const google::protobuf::MessageLite& m) { return encode_frame(m, size_t{1} << 26); }

v1::ClientMessage hello(uint32_t version, uint32_t viewport = 64) {
  v1::ClientMessage m;
  auto* h = m.mutable_hello();
  h->set_max_version(version);
  h->set_min_version(1);
  h->set_viewport_width(viewport);
  h->set_viewport_height(viewport);
  h->set_client_name("fuzz-seed");
  return m;
}

v1::ClientMessage list() {
  v1::ClientMessage m;
  m.mutable_list_datasets();
  return m;
}

v1::ClientMessage open(const std::string& name) {
  v1::ClientMessage m;
  m.mutable_open_dataset()->set_name(name);
  return m;
}

v1::ClientMessage view(uint64_t id, int M, int J, const std::string& wavelet, v1::Coding coding,
                       bool interacting = false) {
  v1::ClientMessage m;
  auto* r = m.mutable_view_request();
  r->set_request_id(id);
  r->mutable_direction()->set_x(1);
  r->mutable_direction()->set_y(0.3);
  r->mutable_direction()->set_z(0.2);
  r->mutable_up()->set_z(1);
  r->set_size(static_cast<uint32_t>(M));
  r->set_levels(static_cast<uint32_t>(J));
  r->set_wavelet(wavelet);
  r->set_coding(coding);
  r->set_interacting(interacting);
  r->set_fit(true);
  return m;
}

v1::ClientMessage cancel(uint64_t id) {
  v1::ClientMessage m;
  m.mutable_cancel()->set_request_id(id);
  return m;
}

std::string stream(const std::vector<v1::ClientMessage>& messages) {
  std::string s;
  for (const auto& m : messages) s += frame(m);
  return s;
}

std::string gzip(const std::string& in, bool gzip_header) {
  z_stream z{};
  if (deflateInit2(&z, 9, Z_DEFLATED, gzip_header ? 31 : 15, 8, Z_DEFAULT_STRATEGY) != Z_OK) throw Error("deflate");
  std::string out(deflateBound(&z, in.size()) + 32, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  if (deflate(&z, Z_FINISH) != Z_STREAM_END) throw Error("deflate");
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

// 4 x 3 x 2 voxels, x fastest: value = 10 i + 100 j + 1000 k - 500.
std::string int16_voxels() {
  std::string s;
  for (int k = 0; k < 2; ++k)
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 4; ++i) {
        const auto v = static_cast<uint16_t>(static_cast<int16_t>(10 * i + 100 * j + 1000 * k - 500));
        s += static_cast<char>(v & 0xff);
        s += static_cast<char>(v >> 8);
      }
  return s;
}

std::string float_voxels() {
  std::string s;
  for (int n = 0; n < 24; ++n) {
    const float f = 0.25f * static_cast<float>(n) - 1.f;
    char b[4];
    std::memcpy(b, &f, 4);
    s.append(b, 4);
  }
  return s;
}

void volume_seeds() {
  const std::string nrrd = "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 3 2\nspacings: 1 1 2\n";
  put("volume_nrrd", "raw_le.nrrd", nrrd + "encoding: raw\nendian: little\n\n" + int16_voxels());
  put("volume_nrrd", "gzip.nrrd", nrrd + "encoding: gzip\nendian: little\n\n" + gzip(int16_voxels(), true));
  put("volume_nrrd", "float_dirs.nrrd",
      "NRRD0004\ntype: float\ndimension: 3\nspace: left-posterior-superior\nsizes: 4 3 2\n"
      "space directions: (0,1,0) (-1,0,0) (0,0,2)\nspace origin: (-10,5,3)\nencoding: raw\nendian: little\n\n" +
          float_voxels());

  // NIfTI-1 single file: 348-byte header, 4 bytes of extension flag, data at 352.
  const auto nifti = [](int16_t datatype, int16_t bitpix, const std::string& data, float slope, float inter) {
    std::string h(352, '\0');
    const auto i32 = [&](size_t at, int32_t v) { std::memcpy(&h[at], &v, 4); };
    const auto i16 = [&](size_t at, int16_t v) { std::memcpy(&h[at], &v, 2); };
    const auto f32 = [&](size_t at, float v) { std::memcpy(&h[at], &v, 4); };
    i32(0, 348);
    const int16_t dim[8] = {3, 4, 3, 2, 1, 1, 1, 1};
    for (int i = 0; i < 8; ++i) i16(40 + 2 * i, dim[i]);
    i16(70, datatype);
    i16(72, bitpix);
    const float pixdim[8] = {1, 1, 1, 2, 1, 1, 1, 1};
    for (int i = 0; i < 8; ++i) f32(76 + 4 * i, pixdim[i]);
    f32(108, 352.f);  // vox_offset
    f32(112, slope);
    f32(116, inter);
    i16(252, 1);  // qform_code: scanner
    f32(268, 0.f);  // quatern_b..d = 0: identity rotation
    std::memcpy(&h[344], "n+1\0", 4);
    return h + data;
  };
  put("volume_nifti", "int16.nii", nifti(4, 16, int16_voxels(), 0.f, 0.f));
  put("volume_nifti", "int16_scaled.nii", nifti(4, 16, int16_voxels(), 0.5f, 100.f));
  put("volume_nifti", "float32.nii", nifti(16, 32, float_voxels(), 0.f, 0.f));

  const std::string mha = "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
                          "DimSize = 4 3 2\nElementSpacing = 1 1 2\n";
  put("volume_mha", "short.mha", mha + "ElementType = MET_SHORT\nElementDataFile = LOCAL\n" + int16_voxels());
  const std::string z = gzip(float_voxels(), false);
  put("volume_mha", "float_zlib.mha",
      mha + "ElementType = MET_FLOAT\nCompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) +
          "\nElementDataFile = LOCAL\n" + z);
  // Every volume seed must be a file the readers accept (else it is no seed).
  for (const fs::path& p : g_volume_seeds) {
    const Volume v = read_volume(p.string());
    if (v.dims != std::array<int, 3>{4, 3, 2}) throw Error(p.string() + ": not read as 4 x 3 x 2");
  }
}

void client_seeds() {
  const std::vector<std::pair<std::string, std::vector<v1::ClientMessage>>> streams = {
      {"hello_list_open_raw_view", {hello(3), list(), open("phantom"), view(1, 32, 2, "haar", v1::CODING_RAW)}},
      {"coded_view", {hello(3), open("phantom"), view(1, 32, 2, "cdf97", v1::CODING_EMBEDDED)}},
      {"v1_raw_view", {hello(1), open("phantom"), view(1, 16, 1, "spline2", v1::CODING_DEFAULT)}},
      {"supersede_cancel",
       {hello(3), open("phantom"), view(1, 32, 2, "haar", v1::CODING_EMBEDDED, true),
        view(2, 32, 2, "haar", v1::CODING_EMBEDDED), cancel(2), cancel(2)}},
      {"bad_name_then_view", {hello(2), open("../etc"), open("phantom"), view(5, 16, 1, "haar", v1::CODING_RAW)}},
      {"no_hello", {list()}},
  };
  for (const auto& [name, messages] : streams) {
    const std::string s = stream(messages);
    put("session", name, s);
    put("frame_decoder", "client_" + name, std::string(1, '\x00') + s);         // chunks of 1 byte
    put("frame_decoder", "client8_" + name, std::string(1, '\x0e') + s);        // chunks of 8 bytes
  }
}

// A real raw view of the phantom (M = 16, J = 1, haar) as the server sends
// it: ServerHello, ViewHeader, the bands in chunks of 64 bytes.
void server_seeds(const DatasetRegistry& registry) {
  v1::ViewRequest request = view(1, 16, 1, "haar", v1::CODING_RAW).view_request();
  ViewLimits limits;
  limits.max_band_queue_bytes = size_t{1} << 20;
  const ViewPlan plan = plan_view(request, *registry.find("phantom"), 0, limits);
  const ViewComputation computed = compute_view(plan, 1);
  std::string s;
  v1::ServerMessage m;
  m.mutable_hello()->set_version(2);
  s += frame(m);
  m.Clear();
  auto* h = m.mutable_view_header();
  h->set_request_id(1);
  h->set_size(static_cast<uint32_t>(plan.size));
  h->set_levels(static_cast<uint32_t>(plan.levels));
  h->set_coding(v1::CODING_RAW);
  for (const BandSlot& b : plan.bands) {
    auto* r = h->add_bands();
    r->set_level(static_cast<uint32_t>(b.level));
    r->set_kind(to_wire(b.kind));
    r->set_size(static_cast<uint32_t>(b.size));
  }
  s += frame(m);
  for (size_t i = 0; i < plan.bands.size(); ++i) {
    const BandSlot& b = plan.bands[i];
    const QuantisedBand q = quantise_band(band_of(computed.bands, b), b.level, b.kind);
    for (v1::Band& chunk : band_to_chunks(q, 1, static_cast<uint32_t>(i), 64)) {
      m.Clear();
      *m.mutable_band() = chunk;
      s += frame(m);
    }
  }
  put("frame_decoder", "server_raw_view", std::string(1, '\x01') + s);
  put("frame_decoder", "server16_raw_view", std::string(1, '\x1f') + s);
}

void coded_seeds(const DatasetRegistry& registry) {
  for (const char* wavelet : {"haar", "spline2", "cdf97"})
    for (int M : {16, 32, 64}) {
      const int J = std::min(2, max_levels(parse_wavelet(wavelet), M));
      if (J < 1) continue;  // the wavelet's reach does not fit this M
      v1::ViewRequest request = view(1, M, J, wavelet, v1::CODING_EMBEDDED).view_request();
      ViewLimits limits;
      limits.max_band_queue_bytes = size_t{1} << 20;
      const ViewPlan plan = plan_view(request, *registry.find("phantom"), 0, limits);
      const ViewComputation computed = compute_view(plan, 1);
      // The forms a server sends (server/coded_view.h), so the fuzzer starts
      // from the option bits of each.
      for (const CoderForm form : {CoderForm::kV3, CoderForm::kV6, CoderForm::kV7, CoderForm::kV8}) {
      // kV7 predicts Haar only, kV8 spline2 too: other views have an earlier form's bytes.
      if (form == CoderForm::kV7 && std::string(wavelet) != "haar") continue;
      if (form == CoderForm::kV8 && std::string(wavelet) != "spline2") continue;
      const auto coded = encode_coded_view(plan, computed, form);
      const size_t n = coded->packets.size();
      for (size_t cut : {size_t{1}, size_t{3}, n}) {
        if (cut == 0 || cut > n) continue;
        const PacketInfo& last = coded->packets[cut - 1];
        std::string buf = coded->layout;
        for (int i = 0; i < 8; ++i) buf += static_cast<char>((last.steps >> (8 * i)) & 0xff);
        buf += coded->bytes.substr(0, last.offset + last.size);
        decode_coded_buffer(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(buf.data()), buf.size()));
        put("coded_payload", std::string(wavelet) + "_" + std::to_string(M) + (form == CoderForm::kV8 ? "_v8" : form == CoderForm::kV7 ? "_v7" : form == CoderForm::kV6 ? "_v6" : "_v3") +
                                 "_packets" + std::to_string(cut),
            buf);
      }
      }
    }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fwvr-fuzz-seeds OUTDIR\n");
    return 2;
  }
  try {
    g_out = argv[1];
    DatasetRegistry registry;
    SpectrumOptions spectrum;
    spectrum.threads = 1;
    registry.add("phantom", voxelise_phantom({16, 16, 16}), spectrum);
    volume_seeds();
    client_seeds();
    server_seeds(registry);
    coded_seeds(registry);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fwvr-fuzz-seeds: %s\n", e.what());
    return 1;
  }
  std::printf("seeds written to %s\n", argv[1]);
  return 0;
}
