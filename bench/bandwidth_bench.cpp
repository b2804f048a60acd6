// fwvr-bandwidth-bench: the slow-link part of the measured study. In-process
// server (with its LinkShaper) and client on 127.0.0.1; never run by ctest.
//
// Sections (CSV files PREFIX<name>.csv with --csv PREFIX, else on stdout with
// a "## name" line before each):
//   links_stages  per link (128 kbit/s, 1 Mbit/s, 10 Mbit/s) x latency (0,
//                 50 ms), per stage of one M^2 J-level view: payload and wire
//                 bytes so far, ms since the request, the model
//                 wire * 8 / kbps + latency (and the same less the shaper's
//                 initial bucket), PSNR against the view's final image, the
//                 exact analytic projection and the smoothed-phantom projection;
//   links_table1  the paper's Table I recomputed for M = 128, 256, 512: whole
//                 images as 8-bit and 16-bit bytes, the approximation and the
//                 details per level as shorts (paper count: 2 bytes per real
//                 coefficient, L^2 per band), fwvr's payload (Hermitian half,
//                 4 L (L/2 + 1) per band) and measured wire bytes; seconds at
//                 128 kbit/s and 1 Mbit/s, next to the measured stage times;
//   rd            rate-distortion: bytes against PSNR for the fwvr stages and
//                 for sending the server's float render whole: raw 8/16 bit,
//                 PNG-16 (common/image_io.h), EXR (float, ZIP) and JPEG 2000
//                 (OpenJPEG tools: quality layers, LRCP, decoded per layer
//                 prefix; and lossless resolution levels, RLCP, decoded with
//                 -r, upsampled); skipped with a notice when opj_compress is
//                 missing; "fwvr_deflate": the fwvr stages with every band's
//                 int16 payload deflated (zlib level 9; an estimate of an
//                 entropy-coding pass the protocol does not have; encode_ms
//                 on the last stage = all bands);
//   interaction   a scripted drag (the direction moves at 10 Hz, interacting
//                 = true) then a settle, over 128 kbit/s and 1 Mbit/s: frames
//                 shown per second, request -> first image, bytes received of
//                 superseded views, the server's queue at each supersede. Two
//                 request policies: every_tick (one request per move, each
//                 superseding the last) and one_in_flight (the viewer's: a
//                 move is requested only once the previous interacting view
//                 has completed, then at once, with the newest direction);
//                 --quick: latency 0 only;
//   interaction_events  one row per request of the drags;
//   interaction_resume  a settled view, then after a delay one interacting request:
//                 its request -> first image time (the frame being written when
//                 the request arrives is completed before anything new).
//   (The sections above stream the raw int16 bands, CODING_RAW; "latency" in
//   them is the shaper's delay each way since protocol v3.)
//   ttq, ttq_curve  protocol v3 coded stream vs raw bands, one settled view per
//                 dataset (phantom, CT head; --dataset) and size (--coded-sizes) at
//                 128 kbit/s and 1 Mbit/s with a 50 ms round trip: PSNR against
//                 the server's float render of every picture as it arrives, the
//                 time to 30..60 dB, and JPEG 2000's bytes for that PSNR (quality
//                 layers of the same render, interpolated) / rate + round trip + 20 ms,
//                 with the view's first picture and the server's slice, FWD and
//                 encode times (ViewDone); the client speaks --protocol (default
//                 5: the header and first packets leave while the stream is coded);
//   drag, drag_events  the 10 Hz scripted drag at 128 kbit/s + 50 ms round trip,
//                 coded (policies pipelined and one_in_flight) and raw
//                 (one_in_flight) in one run: pictures per second and the
//                 median PSNR of the pictures against the float render of
//                 their own direction.
// The coded sections (ttq, drag) add the CT head from --data (CMake's
// FWVR_DATA_DIR), skipped with a notice when it is absent; --dataset picks
// their datasets instead (phantom, cthead, mr, iguana; repeatable).
// Options: --phantom N (256; with M = N the pixel is one voxel), --size M (256), --levels J (3), --wavelet W
// (haar), --drag-s S (3), --quick (phantom 128, M 128, 1 s drag, fewer runs),
// --csv PREFIX, --tmp DIR (JPEG 2000 scratch, default /tmp), --dump DIR (reference
// and stage images as .pfm), --only resume|interaction|rd|ttq|drag|coded (that
// section alone; coded = ttq + drag).

#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <numeric>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <zlib.h>

#include "bench/csv.h"
#include "bench/loopback_link.h"
#include "client/stream_client.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/image_io.h"
#include "render/image_metrics.h"
#include "server/phantom.h"
#include "common/wire.h"
#include "render/offline_render.h"
#include "common/image_synthesis.h"
#include "common/timing.h"
#include "server/quantiser.h"
#include "server/slice_extractor.h"
#include "server/volume_io.h"
#include "server/session.h"
#include "server/stream_server.h"
#include "server/view_plan.h"

#ifndef FWVR_DATA_DIR
#define FWVR_DATA_DIR ""
#endif

namespace {

using namespace fwvr;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;


// One CSV section: a file PREFIX<name>.csv, or stdout under "## name".
struct Csv : CsvFile {
  Csv(const std::string& prefix, const std::string& name, const std::string& header)
      : CsvFile(prefix.empty() ? std::string() : prefix + name + ".csv", header, name) {}
};

// PSNR capped for CSV (a lossless match gives +inf).
double db(double x) { return std::isfinite(x) ? x : 999.0; }

size_t message_frame_bytes(const v1::ServerMessage& m) { return frame_size(m.ByteSizeLong()); }

uint64_t message_request(const v1::ServerMessage& m) {
  if (m.has_view_header()) return m.view_header().request_id();
  if (m.has_band()) return m.band().request_id();
  if (m.has_view_done()) return m.view_done().request_id();
  if (m.has_packet()) return m.packet().request_id();
  return 0;
}

struct Setup {
  int phantom = 128;
  int size = 256;
  int levels = 3;
  Wavelet wavelet = kDefaultWavelet;
  Vec3 direction{1, 0.35, 0.2};
  Vec3 up{0, 0, 1};
  double pixel() const { return static_cast<double>(phantom) / size; }  // fit: extent N / M
  ViewParams params() const {
    ViewParams p;
    p.direction = direction;
    p.up = up;
    p.size = size;
    p.levels = levels;
    p.wavelet = wavelet;
    p.fit = true;
    p.coding = "raw";  // the int16 bands; the coded sections set "embedded"
    return p;
  }
};

struct References {
  Image analytic;  // exact projection of the ellipsoids
  Image smoothed;  // exact projection of the smoothed field the voxeliser samples
  Image render;    // the server's float picture: FVR, J = 0, same spectrum options
};

References make_references(const Setup& s) {
  References r;
  const ViewBasis basis = make_view_basis(s.direction, s.up);
  const auto ell = head_phantom();
  const std::array<int, 3> dims{s.phantom, s.phantom, s.phantom};
  r.analytic = project_phantom(ell, dims, basis, s.size, s.pixel());
  r.smoothed = project_smoothed_phantom(ell, dims, basis, s.size, s.pixel());
  RenderOptions o;
  o.phantom_size = s.phantom;
  o.direction = s.direction;
  o.up = s.up;
  o.size = s.size;
  o.pixel = s.pixel();
  o.levels = 0;
  r.render = render_offline(o).image;
  return r;
}

struct StageRecord {
  StageEvent event;
  Image image;
  uint64_t payload = 0;
};

// One complete view over a shaped link.
std::vector<StageRecord> shaped_view(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s, double kbps,
                                     double latency, size_t* burst) {
  const StreamServerOptions o = bench::quiet_server_options(kbps, latency);
  bench::LoopbackLink link(registry, o, std::chrono::milliseconds(120000));
  std::vector<StageRecord> out;
  const ViewSummary v = link.client().render(s.params(), [&](const StageEvent& e) {
    StageRecord r;
    r.event = e;
    r.event.image = nullptr;
    r.image = *e.image;
    out.push_back(std::move(r));
  });
  // Payload so far: 4 L (L/2 + 1) per band, in sending order, per stage.
  uint64_t payload = 0;
  int band = 0;
  for (auto& r : out) {
    const int need = r.event.stage == 0 ? 1 : 1 + 3 * r.event.stage;
    for (; band < need && band < v.header.bands_size(); ++band) payload += band_payload_bytes(static_cast<int>(v.header.bands(band).size()));
    r.payload = payload;
  }
  if (burst) *burst = LinkShaper(o.link).chunk_bytes();
  return out;
}

// ------------------------------------------------------------------ links + Table I

void links_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s, const References& ref,
                   bool quick, const std::string& prefix,
                   std::map<std::pair<int, int>, std::vector<StageRecord>>& runs) {
  Csv csv(prefix, "links_stages",
          "kbps,latency_ms,size,levels,stage,level,payload_bytes,wire_bytes,ms,model_ms,model_minus_bucket_ms,"
          "reconstruction_ms,psnr_final_db,psnr_analytic_db,psnr_smoothed_db,psnr_render_db");
  const std::vector<double> rates = {128.0, 1000.0, 10000.0};
  const std::vector<double> latencies = quick ? std::vector<double>{0.0, 50.0} : std::vector<double>{0.0, 50.0};
  for (double kbps : rates) {
    for (double latency : latencies) {
      size_t burst = 0;
      auto stages = shaped_view(registry, s, kbps, latency, &burst);
      const Image& final_image = stages.back().image;
      for (const auto& r : stages) {
        const double wire = static_cast<double>(r.event.bytes_received);
        const double model = wire * 8 / kbps + latency;
        const double model_b = std::max(0.0, wire - static_cast<double>(burst)) * 8 / kbps + latency;
        csv.row("%.0f,%.0f,%d,%d,%d,%d,%llu,%llu,%.1f,%.1f,%.1f,%.3f,%.2f,%.2f,%.2f,%.2f", kbps, latency, s.size,
                s.levels, r.event.stage, r.event.level, static_cast<unsigned long long>(r.payload),
                static_cast<unsigned long long>(r.event.bytes_received), r.event.ms_since_request, model, model_b,
                r.event.reconstruction_ms, db(psnr(r.image, final_image)), db(psnr(r.image, ref.analytic)),
                db(psnr(r.image, ref.smoothed)), db(psnr(r.image, ref.render)));
      }
      runs[{static_cast<int>(kbps), static_cast<int>(latency)}] = std::move(stages);
    }
  }
}

void table1_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s,
                    const std::map<std::pair<int, int>, std::vector<StageRecord>>& runs, const std::string& prefix) {
  Csv csv(prefix, "links_table1",
          "size,levels,item,level,bands,paper_bytes,payload_bytes,wire_bytes,s_128k_paper,s_1m_paper,s_128k_wire,"
          "s_1m_wire,measured_128k_s,measured_1m_s");
  // Wire bytes per stage from an unshaped view of each size.
  bench::LoopbackLink link(registry, bench::quiet_server_options(), std::chrono::milliseconds(60000));
  StreamClient& client = link.client();
  for (int m : {128, 256, 512}) {
    Setup t = s;
    t.size = m;
    std::vector<uint64_t> wire;
    client.render(t.params(), [&](const StageEvent& e) { wire.push_back(e.bytes_received); });
    const auto rate = [](double bytes, double kbps) { return bytes * 8 / (kbps * 1000); };
    const auto measured = [&](int kbps, int stage, bool whole) -> double {
      if (m != s.size) return NAN;
      auto it = runs.find({kbps, 0});
      if (it == runs.end() || stage >= static_cast<int>(it->second.size())) return NAN;
      const double t1 = it->second[stage].event.ms_since_request;
      const double t0 = (whole || stage == 0) ? 0 : it->second[stage - 1].event.ms_since_request;
      return (t1 - t0) / 1000;
    };
    const double full8 = static_cast<double>(m) * m, full16 = 2.0 * m * m;
    csv.row("%d,%d,full_8bit,0,0,%.0f,%.0f,,%.3f,%.3f,,,,", m, s.levels, full8, full8, rate(full8, 128),
            rate(full8, 1000));
    csv.row("%d,%d,full_16bit,0,0,%.0f,%.0f,,%.3f,%.3f,,,,", m, s.levels, full16, full16, rate(full16, 128),
            rate(full16, 1000));
    const int J = s.levels;
    for (int stage = 0; stage <= J; ++stage) {
      const int level = stage == 0 ? J : J - stage + 1;
      const int bands = stage == 0 ? 1 : 3;
      const double l = static_cast<double>(m >> level);
      const double paper = 2.0 * l * l * bands;
      const double payload = static_cast<double>(band_payload_bytes(m >> level)) * bands;
      const double w = static_cast<double>(wire[stage]) - (stage ? static_cast<double>(wire[stage - 1]) : 0.0);
      csv.row("%d,%d,%s,%d,%d,%.0f,%.0f,%.0f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f", m, J,
              stage == 0 ? "approximation" : "details", level, bands, paper, payload, w, rate(paper, 128),
              rate(paper, 1000), rate(w, 128), rate(w, 1000), measured(128, stage, false), measured(1000, stage, false));
    }
    const double total = static_cast<double>(wire.back());
    csv.row("%d,%d,stream_total,1,%d,%.0f,%.0f,%.0f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f", m, J, 1 + 3 * J, full16,
            static_cast<double>(band_payload_bytes(m)), total, rate(full16, 128), rate(full16, 1000),
            rate(total, 128), rate(total, 1000), measured(128, J, true), measured(1000, J, true));
  }
}

// ------------------------------------------------------------------ rate-distortion

bool have_tool(const char* name) {
  const std::string cmd = std::string("command -v ") + name + " >/dev/null 2>&1";
  return std::system(cmd.c_str()) == 0;
}

void run_or_throw(const std::string& cmd) {
  const int rc = std::system((cmd + " >/dev/null 2>&1").c_str());
  require(rc == 0, "command failed (" + std::to_string(rc) + "): " + cmd);
}

uint16_t window_code(float v, const PngWindow& w) {
  // The mapping of common/image_io.cpp: t = (v - lo) / (hi - lo) clamped, lround(t 65535).
  double t = (static_cast<double>(v) - w.lo) / (static_cast<double>(w.hi) - w.lo);
  t = std::clamp(t, 0.0, 1.0);
  return static_cast<uint16_t>(std::lround(t * 65535.0));
}

Image decode_codes(const std::vector<uint16_t>& q, int w, int h, const PngWindow& win, double maxval) {
  Image out(w, h);
  for (size_t i = 0; i < q.size(); ++i) out.pixels[i] = static_cast<float>(win.lo + (win.hi - win.lo) * (q[i] / maxval));
  return out;
}

void write_pgm16(const std::string& path, const Image& img, const PngWindow& win) {
  std::ofstream f(path, std::ios::binary);
  f << "P5\n" << img.width << " " << img.height << "\n65535\n";
  for (float v : img.pixels) {
    const uint16_t q = window_code(v, win);
    const char b[2] = {static_cast<char>(q >> 8), static_cast<char>(q & 0xff)};
    f.write(b, 2);
  }
  require(static_cast<bool>(f), path + ": write failed");
}

// Reads a binary PGM (8 or 16 bit) into codes scaled to 0..65535.
std::vector<uint16_t> read_pgm(const std::string& path, int& w, int& h) {
  std::ifstream f(path, std::ios::binary);
  require(static_cast<bool>(f), path + ": cannot read");
  // Header tokens, skipping '#' comments (OpenJPEG writes "#OpenJPEG-2.5.0").
  const auto token = [&f]() {
    std::string t;
    while (f >> t && t[0] == '#') {
      std::string rest;
      std::getline(f, rest);
    }
    return t;
  };
  const std::string magic = token();
  int maxval = 0;
  try {
    w = std::stoi(token());
    h = std::stoi(token());
    maxval = std::stoi(token());
  } catch (const std::exception&) {
    throw Error(path + ": bad PGM header");
  }
  f.get();
  require(magic == "P5" && w > 0 && h > 0 && w <= 1 << 14 && h <= 1 << 14 && maxval > 0 && maxval <= 65535,
          path + ": not a binary PGM");
  std::vector<uint16_t> q(static_cast<size_t>(w) * h);
  for (auto& x : q) {
    if (maxval > 255) {
      unsigned char b[2];
      f.read(reinterpret_cast<char*>(b), 2);
      x = static_cast<uint16_t>((b[0] << 8) | b[1]);
    } else {
      x = static_cast<uint16_t>(f.get());
    }
    x = static_cast<uint16_t>(std::lround(x * 65535.0 / maxval));
  }
  require(static_cast<bool>(f), path + ": truncated");
  return q;
}

// Bilinear upsampling of a reduced JPEG 2000 decode to size x size. OpenJPEG's
// reduced image at factor k holds the low-pass samples, centred like pixel
// blocks: sample (i, j) covers pixels [i 2^k, (i + 1) 2^k).
Image upsample(const Image& small, int size) {
  if (small.width == size) return small;
  const double f = static_cast<double>(small.width) / size;
  Image out(size, size);
  for (int r = 0; r < size; ++r) {
    const double y = std::clamp((r + 0.5) * f - 0.5, 0.0, small.height - 1.0);
    const int y0 = static_cast<int>(y), y1 = std::min(y0 + 1, small.height - 1);
    for (int c = 0; c < size; ++c) {
      const double x = std::clamp((c + 0.5) * f - 0.5, 0.0, small.width - 1.0);
      const int x0 = static_cast<int>(x), x1 = std::min(x0 + 1, small.width - 1);
      const double a = x - x0, b = y - y0;
      out.at(c, r) = static_cast<float>((1 - a) * (1 - b) * small.at(x0, y0) + a * (1 - b) * small.at(x1, y0) +
                                        (1 - a) * b * small.at(x0, y1) + a * b * small.at(x1, y1));
    }
  }
  return out;
}

// Byte offsets at which each group of packets ends in a codestream written
// with -SOP: every packet starts with an SOP marker (FF 91, Lsop = 4, Nsop),
// and FF 91 cannot occur inside packet data (bit stuffing after FF), so the
// markers can be found by scanning. Packet k (in progression order) starts at
// the k-th SOP; group g (a layer in LRCP, a resolution in RLCP) holds
// `per_group` packets, so its prefix ends where packet (g + 1) per_group
// starts, the last one at the end of the file. (opj_compress -x, the index
// file, is disabled in OpenJPEG 2.5: "Index file generation is currently
// broken".) Returns an empty vector when the count does not match.
std::vector<long> sop_prefix_ends(const std::string& path, int groups, int per_group) {
  std::ifstream f(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::vector<long> starts;
  for (size_t i = 0; i + 3 < bytes.size(); ++i) {
    if (static_cast<unsigned char>(bytes[i]) == 0xFF && static_cast<unsigned char>(bytes[i + 1]) == 0x91 &&
        bytes[i + 2] == 0 && bytes[i + 3] == 4)
      starts.push_back(static_cast<long>(i));
  }
  if (starts.size() != static_cast<size_t>(groups) * per_group) return {};
  std::vector<long> end(groups);
  for (int g = 0; g < groups; ++g)
    end[g] = g + 1 < groups ? starts[static_cast<size_t>(g + 1) * per_group] + 2  // + EOC marker
                            : static_cast<long>(bytes.size());
  return end;
}

struct RdRow {
  std::string method, config;
  double bytes;
  Image image;
  double encode_ms = NAN, decode_ms = NAN;
};

// Bytes of `data` after zlib's deflate at level 9 (what an entropy-coding
// pass over a band's int16 payload would send; not part of the protocol).
size_t deflated_bytes(const std::vector<int16_t>& data) {
  const uLong in = static_cast<uLong>(data.size() * sizeof(int16_t));
  std::vector<Bytef> out(compressBound(in));
  uLongf out_len = static_cast<uLongf>(out.size());
  require(compress2(out.data(), &out_len, reinterpret_cast<const Bytef*>(data.data()), in, 9) == Z_OK,
          "zlib compress2 failed");
  return out_len;
}

// The streamed view's bands recomputed by the server's own path (plan_view
// + compute_view on its spectrum), quantised as sent, each deflated:
// cumulative deflated payload per stage (stage k = A_J plus the details of
// levels J .. J - k + 1), and the encode time of all stages.
std::vector<double> deflated_stage_payloads(const DatasetRegistry& registry, const Setup& s, double* encode_ms) {
  const Dataset* ds = registry.find("phantom");
  require(ds != nullptr, "phantom dataset missing");
  const ViewPlan plan = plan_view(make_view_request(s.params(), 1), *ds, 0, ViewLimits{});
  const ViewComputation view = compute_view(plan, 1);
  const auto t0 = Clock::now();
  std::vector<double> stages;
  double total = 0;
  for (const BandSlot& slot : plan.bands) {
    total += static_cast<double>(
        deflated_bytes(quantise_band(band_of(view.bands, slot), slot.level, slot.kind).values));
    if (slot.kind == BandKind::kApproximation || slot.kind == BandKind::kDetail3) stages.push_back(total);
  }
  *encode_ms = ms_since(t0);
  return stages;
}

// JPEG 2000 of the server's float render `img` (16-bit codes in `win`), as
// quality layers: one LRCP codestream with SOP markers, one row per layer
// prefix (bytes up to the layer's end, its decoded picture). Empty, with a
// notice, without the OpenJPEG tools.
std::vector<RdRow> jpeg2000_layer_rows(const Image& img, const PngWindow& win, const std::string& base) {
  std::vector<RdRow> rows;
  if (!have_tool("opj_compress") || !have_tool("opj_decompress")) {
    std::fprintf(stderr,
                 "notice: opj_compress/opj_decompress not found (Debian package libopenjp2-tools): "
                 "JPEG 2000 rows skipped\n");
    return rows;
  }
  write_pgm16(base + ".pgm", img, win);
  // Compression ratios against the 16-bit raw size; 1 = lossless.
  const std::vector<int> ratios = {1000, 500, 250, 120, 60, 30, 15, 8, 4, 2, 1};
  std::string r_arg;
  for (int x : ratios) r_arg += (r_arg.empty() ? "" : ",") + std::to_string(x);
  auto t0 = Clock::now();
  run_or_throw("opj_compress -i " + base + ".pgm -o " + base + "_q.j2k -n 6 -p LRCP -SOP -r " + r_arg);
  const double enc_q = ms_since(t0);
  // Packets per layer: one per resolution (one component, one precinct each).
  const auto q_ends = sop_prefix_ends(base + "_q.j2k", static_cast<int>(ratios.size()), 6);
  if (q_ends.empty()) std::fprintf(stderr, "notice: SOP markers not as expected; layer bytes from the ratio\n");
  for (size_t l = 1; l <= ratios.size(); ++l) {
    t0 = Clock::now();
    run_or_throw("opj_decompress -i " + base + "_q.j2k -o " + base + "_d.pgm -l " + std::to_string(l));
    const double dec = ms_since(t0);
    int w = 0, h = 0;
    const auto q = read_pgm(base + "_d.pgm", w, h);
    const double bytes = q_ends.empty() ? 2.0 * img.pixels.size() / ratios[l - 1] : static_cast<double>(q_ends[l - 1]);
    rows.push_back({"jpeg2000_layers", "layers" + std::to_string(l) + "_ratio" + std::to_string(ratios[l - 1]),
                    bytes, decode_codes(q, w, h, win, 65535.0), enc_q, dec});
  }
  for (const char* suffix : {".pgm", "_q.j2k", "_d.pgm"}) fs::remove(base + suffix);
  return rows;
}

void rd_section(const DatasetRegistry& registry, const Setup& s, const References& ref,
                const std::vector<StageRecord>& stream, const std::string& tmp_dir, const std::string& prefix) {
  std::vector<RdRow> rows;
  for (const auto& r : stream) {
    rows.push_back({"fwvr", "stage" + std::to_string(r.event.stage), static_cast<double>(r.event.bytes_received),
                    r.image});
  }
  // The same stages with every band deflated (an estimate: the images are
  // the stream's, as deflate is lossless; the frame overhead is the
  // stream's wire bytes less its payload).
  {
    double encode_ms = 0;
    const std::vector<double> deflated = deflated_stage_payloads(registry, s, &encode_ms);
    for (const auto& r : stream) {
      const size_t k = static_cast<size_t>(r.event.stage);
      if (k >= deflated.size()) continue;
      const double overhead = static_cast<double>(r.event.bytes_received) - static_cast<double>(r.payload);
      rows.push_back({"fwvr_deflate", "stage" + std::to_string(r.event.stage), deflated[k] + overhead, r.image,
                      k + 1 == deflated.size() ? encode_ms : NAN});
    }
  }
  const Image& img = ref.render;
  const PngWindow win = auto_window(img);
  // Raw quantised images, no container (Table I's "full images").
  for (int bits : {8, 16}) {
    const double maxval = bits == 8 ? 255.0 : 65535.0;
    Image q(img.width, img.height);
    for (size_t i = 0; i < img.pixels.size(); ++i) {
      double t = std::clamp((static_cast<double>(img.pixels[i]) - win.lo) / (win.hi - win.lo), 0.0, 1.0);
      q.pixels[i] = static_cast<float>(win.lo + (win.hi - win.lo) * std::round(t * maxval) / maxval);
    }
    rows.push_back({"raw", std::to_string(bits) + "bit", static_cast<double>(img.pixels.size()) * bits / 8 + 8, q});
  }
  const std::string base = tmp_dir + "/fwvr_rd_" + std::to_string(::getpid());
  {
    const auto t0 = Clock::now();
    write_image(base + ".png", img);
    const double enc = ms_since(t0);
    std::vector<uint16_t> codes(img.pixels.size());
    for (size_t i = 0; i < codes.size(); ++i) codes[i] = window_code(img.pixels[i], win);
    // + 8 bytes: the window (two floats) the receiver needs to undo the mapping.
    RdRow r{"png16", "zlib", static_cast<double>(fs::file_size(base + ".png")) + 8,
            decode_codes(codes, img.width, img.height, win, 65535.0), enc};
    rows.push_back(std::move(r));
    fs::remove(base + ".png");
  }
  {
    const auto t0 = Clock::now();
    write_image(base + ".exr", img);
    const double enc = ms_since(t0);
    const auto t1 = Clock::now();
    Image back = read_image(base + ".exr");
    rows.push_back({"exr", "float_zip", static_cast<double>(fs::file_size(base + ".exr")), back, enc, ms_since(t1)});
    fs::remove(base + ".exr");
  }
  for (RdRow& r : jpeg2000_layer_rows(img, win, base)) rows.push_back(std::move(r));
  if (have_tool("opj_compress") && have_tool("opj_decompress")) {
    write_pgm16(base + ".pgm", img, win);
    // Resolution progression, lossless (5/3), J levels like fwvr: decode the
    // prefix of resolutions 0..J-k with -r k and upsample.
    auto t0 = Clock::now();
    run_or_throw("opj_compress -i " + base + ".pgm -o " + base + "_r.j2k -n " + std::to_string(s.levels + 1) +
                 " -p RLCP -SOP");
    const double enc_r = ms_since(t0);
    const auto r_ends = sop_prefix_ends(base + "_r.j2k", s.levels + 1, 1);
    if (r_ends.empty()) std::fprintf(stderr, "notice: SOP markers not as expected; resolution bytes = whole file\n");
    for (int k = s.levels; k >= 0; --k) {
      t0 = Clock::now();
      run_or_throw("opj_decompress -i " + base + "_r.j2k -o " + base + "_d.pgm -r " + std::to_string(k));
      const double dec = ms_since(t0);
      int w = 0, h = 0;
      const auto q = read_pgm(base + "_d.pgm", w, h);
      const double bytes = r_ends.empty() ? static_cast<double>(fs::file_size(base + "_r.j2k"))
                                          : static_cast<double>(r_ends[s.levels - k]);
      rows.push_back({"jpeg2000_resolutions", "reduce" + std::to_string(k), bytes,
                      upsample(decode_codes(q, w, h, win, 65535.0), s.size), enc_r, dec});
    }
    for (const char* suffix : {".pgm", "_r.j2k", "_d.pgm"}) fs::remove(base + suffix);
  }
  Csv csv(prefix, "rd",
          "method,config,bytes,psnr_analytic_db,psnr_smoothed_db,psnr_render_db,nrmse_analytic,model_128k_ms,"
          "model_1m_ms,encode_ms,decode_ms");
  for (const auto& r : rows) {
    csv.row("%s,%s,%.0f,%.2f,%.2f,%.2f,%.5f,%.1f,%.1f,%.2f,%.2f", r.method.c_str(), r.config.c_str(), r.bytes,
            db(psnr(r.image, ref.analytic)), db(psnr(r.image, ref.smoothed)), db(psnr(r.image, ref.render)),
            nrmse(r.image, ref.analytic), r.bytes * 8 / 128, r.bytes * 8 / 1000, r.encode_ms, r.decode_ms);
  }
}

// ------------------------------------------------------------------ interaction

struct RequestLog {
  uint64_t id = 0;
  bool interacting = true;
  double sent_ms = 0;              // since the drag started
  double first_image_ms = NAN;     // request -> its first stage
  double done_ms = NAN;            // request -> its last stage
  int stages = 0;
  uint64_t bytes = 0;              // frames of this request received
  uint64_t prev_bytes_after = 0;   // frames of the previous request received after this one was sent
  size_t queued_before = 0;        // server send queue just before this request was sent
  bool completed = false;
};

class Driver {
 public:
  Driver(StreamClient& client, StreamServer& server) : client_(client), server_(server) {}

  uint64_t send(const ViewParams& p, Clock::time_point t0) {
    RequestLog r;
    const auto st = server_.session_stats();
    r.queued_before = st.empty() ? 0 : st.front().queued_bytes;
    r.interacting = p.interacting;
    r.sent_ms = ms_since(t0);
    r.id = client_.request_view(p);
    sent_at_[r.id] = Clock::now();
    logs_.push_back(r);
    return r.id;
  }

  // Polls until `until`; returns false when nothing more is expected.
  void poll_until(Clock::time_point until) {
    for (int guard = 0; guard < 1000000; ++guard) {
      const auto now = Clock::now();
      if (now >= until) return;
      const auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(until - now) + std::chrono::milliseconds(1);
      auto m = client_.poll(wait, [&](const StageEvent& e) { on_stage(e); });
      if (!m) continue;
      const uint64_t id = message_request(*m);
      if (id == 0) continue;
      RequestLog* r = find(id);
      if (!r) continue;
      r->bytes += message_frame_bytes(*m);
      // A superseded view's frame: counted against the request that superseded it.
      if (id < client_.current_request()) {
        if (RequestLog* next = find(id + 1)) next->prev_bytes_after += message_frame_bytes(*m);
      }
      if (m->has_view_done() && !m->view_done().cancelled()) r->completed = true;
    }
  }

  // Polls until request `id` is complete or `limit` passes.
  void finish(uint64_t id, Clock::time_point limit) {
    while (Clock::now() < limit) {
      RequestLog* r = find(id);
      if (r && r->completed) return;
      poll_until(std::min(limit, Clock::now() + std::chrono::milliseconds(50)));
    }
  }

  std::vector<RequestLog>& logs() { return logs_; }
  bool completed(uint64_t id) {
    const RequestLog* r = find(id);
    return r && r->completed;
  }
  int frames_shown_between(double a_ms, double b_ms) const {
    int n = 0;
    for (double t : shown_at_)
      if (t >= a_ms && t < b_ms) ++n;
    return n;
  }
  void set_origin(Clock::time_point t0) { t0_ = t0; }
  // Keep the last picture of every request (for PSNRs).
  void capture_images() { capture_ = true; }
  const Image* last_image(uint64_t id) const {
    auto it = last_image_.find(id);
    return it == last_image_.end() ? nullptr : &it->second;
  }

 private:
  RequestLog* find(uint64_t id) {
    for (auto& r : logs_)
      if (r.id == id) return &r;
    return nullptr;
  }
  void on_stage(const StageEvent& e) {
    RequestLog* r = find(e.request_id);
    if (!r) return;
    if (capture_) last_image_[e.request_id] = *e.image;
    if (r->stages == 0) r->first_image_ms = e.ms_since_request;
    r->stages++;
    if (e.last) r->done_ms = e.ms_since_request;
    shown_at_.push_back(ms_since(t0_));
  }

  StreamClient& client_;
  StreamServer& server_;
  std::vector<RequestLog> logs_;
  std::map<uint64_t, Clock::time_point> sent_at_;
  std::vector<double> shown_at_;
  Clock::time_point t0_ = Clock::now();
  bool capture_ = false;
  std::map<uint64_t, Image> last_image_;
};

double median(std::vector<double> x) {
  x.erase(std::remove_if(x.begin(), x.end(), [](double v) { return !std::isfinite(v); }), x.end());
  if (x.empty()) return NAN;
  std::sort(x.begin(), x.end());
  return x[x.size() / 2];
}
double maximum(const std::vector<double>& x) {
  double m = NAN;
  for (double v : x)
    if (std::isfinite(v)) m = std::isfinite(m) ? std::max(m, v) : v;
  return m;
}

void interaction_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s, double drag_s,
                         bool quick, const std::string& prefix) {
  Csv summary(prefix, "interaction",
              "kbps,latency_ms,policy,hz,drag_s,requests,views_shown,frames_shown,fps,first_image_median_ms,"
              "first_image_max_ms,approx_wire_bytes,approx_model_ms,superseded_views,superseded_bytes_received,"
              "server_queued_at_supersede_bytes,server_dropped_inferred_bytes,settle_first_image_ms,settle_done_ms,"
              "settle_bytes");
  Csv events(prefix, "interaction_events",
             "kbps,latency_ms,policy,request,interacting,sent_ms,first_image_ms,done_ms,stages,bytes,completed,"
             "queued_before_bytes,prev_bytes_after");
  const double hz = 10;
  const int ticks = std::max(1, static_cast<int>(std::lround(drag_s * hz)));
  for (double kbps : {128.0, 1000.0}) {
    for (double latency : quick ? std::vector<double>{0.0} : std::vector<double>{0.0, 50.0})
    for (const bool one_in_flight : {false, true}) {
      const char* policy = one_in_flight ? "one_in_flight" : "every_tick";
      bench::LoopbackLink link(registry, bench::quiet_server_options(kbps, latency), std::chrono::milliseconds(60000));
      Driver d(link.client(), link.server());
      // Interacting approximation alone: its wire bytes (unshaped by design of the count).
      const auto t0 = Clock::now();
      d.set_origin(t0);
      ViewParams p = s.params();
      // Rotation about z, 3 degrees per tick (30 deg/s at 10 Hz), elevation fixed.
      const auto dir = [&](int k) {
        const double a = 0.35 + k * 3.0 * M_PI / 180;
        return Vec3{std::cos(a), std::sin(a), 0.2};
      };
      const auto tick_time = [&](int k) { return t0 + std::chrono::microseconds(static_cast<long>(k * 1e6 / hz)); };
      if (!one_in_flight) {
        for (int k = 0; k < ticks; ++k) {
          p.direction = dir(k);
          p.interacting = true;
          d.send(p, t0);
          d.poll_until(tick_time(k + 1));
        }
      } else {
        // The direction of the moment is dir(k), k = the tick now; a request
        // goes out when the previous one is complete and the direction moved.
        int sent_tick = -1;
        uint64_t outstanding = 0;
        for (auto now = Clock::now(); now < tick_time(ticks); now = Clock::now()) {
          const int k = std::min(ticks - 1, static_cast<int>(ms_since(t0) * hz / 1000));
          const bool free = outstanding == 0 || d.completed(outstanding);
          if (free && k != sent_tick) {
            p.direction = dir(k);
            p.interacting = true;
            outstanding = d.send(p, t0);
            sent_tick = k;
          }
          d.poll_until(std::min(tick_time(ticks), now + std::chrono::milliseconds(2)));
        }
      }
      p.direction = dir(ticks - 1);
      p.interacting = false;
      const uint64_t settle = d.send(p, t0);
      const double drag_end_ms = ticks * 1000.0 / hz;
      d.finish(settle, Clock::now() + std::chrono::seconds(60));
      auto& logs = d.logs();
      std::vector<double> first;
      uint64_t superseded_bytes = 0, queued = 0, dropped = 0, approx_bytes = 0;
      int views_shown = 0, superseded = 0, requests = 0;
      for (size_t i = 0; i < logs.size(); ++i) {
        const auto& r = logs[i];
        if (r.interacting) {
          requests++;
          first.push_back(r.first_image_ms);
          if (r.stages > 0) views_shown++;
          if (r.completed && !approx_bytes) approx_bytes = r.bytes;
        }
        if (i + 1 < logs.size() && !r.completed) {
          superseded++;
          superseded_bytes += r.bytes;
        }
        if (i > 0) {
          queued += r.queued_before;
          dropped += r.queued_before > r.prev_bytes_after ? r.queued_before - r.prev_bytes_after : 0;
        }
        events.row("%.0f,%.0f,%s,%llu,%d,%.1f,%.1f,%.1f,%d,%llu,%d,%zu,%llu", kbps, latency, policy,
                   static_cast<unsigned long long>(r.id), r.interacting ? 1 : 0, r.sent_ms, r.first_image_ms,
                   r.done_ms, r.stages, static_cast<unsigned long long>(r.bytes), r.completed ? 1 : 0,
                   r.queued_before, static_cast<unsigned long long>(r.prev_bytes_after));
      }
      const int frames = d.frames_shown_between(0, drag_end_ms);
      const auto& st = logs.back();
      const double approx_model = static_cast<double>(approx_bytes) * 8 / kbps + latency;
      summary.row("%.0f,%.0f,%s,%.0f,%.1f,%d,%d,%d,%.2f,%.1f,%.1f,%llu,%.1f,%d,%llu,%llu,%llu,%.1f,%.1f,%llu", kbps,
                  latency, policy, hz, drag_end_ms / 1000, requests, views_shown, frames, frames / (drag_end_ms / 1000),
                  median(first), maximum(first), static_cast<unsigned long long>(approx_bytes), approx_model,
                  superseded, static_cast<unsigned long long>(superseded_bytes),
                  static_cast<unsigned long long>(queued), static_cast<unsigned long long>(dropped),
                  st.first_image_ms, st.done_ms, static_cast<unsigned long long>(st.bytes));
    }
  }
}

// Settled view, then one interacting request `delay` ms after it.
void resume_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s, bool quick,
                    const std::string& prefix) {
  Csv csv(prefix, "interaction_resume",
          "kbps,latency_ms,delay_ms,first_image_ms,approx_model_ms,excess_ms,settled_bytes_before,"
          "settled_bytes_after,server_queued_before_bytes,settled_stages_shown");
  for (double kbps : {128.0, 1000.0}) {
    // Delays into the settled view's stream: up to ~half its duration at
    // 128 kbit/s (levels 3, 2 and the first level-1 bands), all of it at 1 Mbit/s.
    std::vector<int> delays = quick ? std::vector<int>{100, 400, 700} : std::vector<int>{};
    if (!quick)
      for (int x = 100; x <= (kbps < 500 ? 4000 : 1200); x += (kbps < 500 ? 150 : 50)) delays.push_back(x);
    for (int delay : delays) {
      const double latency = 0;
      bench::LoopbackLink link(registry, bench::quiet_server_options(kbps, latency), std::chrono::milliseconds(60000));
      Driver d(link.client(), link.server());
      const auto t0 = Clock::now();
      d.set_origin(t0);
      ViewParams p = s.params();
      d.send(p, t0);
      d.poll_until(t0 + std::chrono::milliseconds(delay));
      const uint64_t settled_before = d.logs()[0].bytes;
      p.direction = Vec3{p.direction.x, p.direction.y + 0.05, p.direction.z};
      p.interacting = true;
      const uint64_t id = d.send(p, t0);
      d.finish(id, Clock::now() + std::chrono::seconds(30));
      const auto& a = d.logs()[0];
      const auto& b = d.logs()[1];
      const double model = static_cast<double>(b.bytes) * 8 / kbps + latency;
      csv.row("%.0f,%.0f,%d,%.1f,%.1f,%.1f,%llu,%llu,%zu,%d", kbps, latency, delay, b.first_image_ms, model,
              b.first_image_ms - model, static_cast<unsigned long long>(settled_before),
              static_cast<unsigned long long>(a.bytes - settled_before), b.queued_before, a.stages);
      (void)id;
    }
  }
}


// ------------------------------------------------------------------ coded stream (protocol v3)

// The server's own float picture of a view (FVR: the slice, one c2r), the
// reference of the coded sections' PSNRs.
Image float_render(const DatasetRegistry& registry, const std::string& dataset, const ViewParams& p) {
  const Dataset* ds = registry.find(dataset);
  require(ds != nullptr, dataset + " dataset missing");
  const ViewPlan plan = plan_view(make_view_request(p, 1), *ds, 0, ViewLimits{});
  SliceRequest r;
  r.basis = to_volume_frame(plan.basis, ds->direction);  // as compute_view: the volume's own axes (the CT head's)
  r.size = plan.size;
  r.pixel = plan.pixel;
  r.kernel = plan.kernel;
  ImageSynthesiser synth(plan.size);
  return synth.synthesise(extract_slice(ds->spectrum, r, 1));
}

// JPEG 2000's bytes for `target` dB from its quality-layer points (psnr,
// bytes), interpolated linearly in log(bytes) between the two layers around
// it; NaN when no layer reaches it.
double j2k_bytes_for(const std::vector<std::pair<double, double>>& points, double target) {
  for (size_t i = 0; i < points.size(); ++i) {
    if (points[i].first < target) continue;
    if (i == 0) return points[0].second;
    const auto [p0, b0] = points[i - 1];
    const auto [p1, b1] = points[i];
    const double t = (target - p0) / (p1 - p0);
    return std::exp(std::log(b0) + t * (std::log(b1) - std::log(b0)));
  }
  return NAN;
}

// Time to quality of one settled view over a shaped link with a 50 ms round
// trip (25 ms each way), per dataset and view size: every picture's PSNR
// against the server's float render of that view as it arrives (coded: the
// client refreshes on every packet, refresh_ms = 0; raw: per stage), and the
// time to 30..60 dB next to JPEG 2000's bytes for that PSNR (quality layers
// of the same render, interpolated in log bytes) / rate + round trip + 20 ms.
void ttq_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s,
                 const std::vector<std::string>& datasets, const std::vector<int>& sizes, const std::string& tmp_dir,
                 const std::string& prefix, uint32_t protocol) {
  Csv curve(prefix, "ttq_curve",
            "dataset,size,kbps,rtt_ms,mode,ms,wire_bytes,stream_bytes,psnr_estimate_db,psnr_render_db,refresh_ms");
  Csv summary(prefix, "ttq",
              "dataset,size,kbps,rtt_ms,mode,target_db,ms,wire_bytes,j2k_bytes,j2k_model_ms,ratio_to_j2k_model,"
              "server_slice_ms,server_fwd_ms,server_encode_ms,first_picture_ms");
  const double rtt = 50;
  const std::vector<double> targets = {30, 35, 40, 45, 50, 60};
  for (const std::string& dataset : datasets) {
    for (int size : sizes) {
      ViewParams p = s.params();
      p.size = size;
      const Image render = float_render(*registry, dataset, p);
      const PngWindow win = auto_window(render);
      std::vector<std::pair<double, double>> j2k;
      for (const RdRow& r : jpeg2000_layer_rows(render, win, tmp_dir + "/fwvr_ttq_" + std::to_string(::getpid())))
        j2k.emplace_back(psnr(r.image, render), r.bytes);
      std::sort(j2k.begin(), j2k.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
      for (double kbps : {128.0, 1000.0}) {
        for (const std::string mode : {"embedded", "raw"}) {
          StreamClientOptions co;
          co.refresh_ms = 0;
          co.max_version = protocol;
          bench::LoopbackLink link(registry, bench::quiet_server_options(kbps, rtt / 2),
                                   std::chrono::milliseconds(120000), dataset, co);
          p.coding = mode;
          std::map<double, std::pair<double, uint64_t>> first;  // target -> (ms, wire bytes)
          double first_picture_ms = NAN;
          const ViewSummary v = link.client().render(p, [&](const StageEvent& e) {
            if (std::isnan(first_picture_ms)) first_picture_ms = e.ms_since_request;
            const double q = psnr(*e.image, render);
            curve.row("%s,%d,%.0f,%.0f,%s,%.1f,%llu,%llu,%.2f,%.2f,%.3f", dataset.c_str(), size, kbps, rtt,
                      mode.c_str(), e.ms_since_request, static_cast<unsigned long long>(e.bytes_received),
                      static_cast<unsigned long long>(e.stream_bytes), e.psnr_db, db(q), e.reconstruction_ms);
            for (double target : targets)
              if (q >= target && !first.count(target)) first[target] = {e.ms_since_request, e.bytes_received};
          });
          for (double target : targets) {
            const double jb = j2k_bytes_for(j2k, target);
            const double model = jb * 8 / kbps + rtt + 20;
            const auto it = first.find(target);
            const double ms = it == first.end() ? NAN : it->second.first;
            // The server's own times of the view (ViewDone; encode = quantise_ms).
            summary.row("%s,%d,%.0f,%.0f,%s,%.0f,%.1f,%llu,%.0f,%.1f,%.2f,%.2f,%.2f,%.2f,%.1f", dataset.c_str(), size,
                        kbps, rtt, mode.c_str(), target, ms,
                        static_cast<unsigned long long>(it == first.end() ? 0 : it->second.second), jb, model,
                        ms / model, v.done.slice_ms(), v.done.fwd_ms(), v.done.quantise_ms(), first_picture_ms);
          }
          std::fprintf(stderr, "ttq: %s %d^2 %.0f kbit/s %s done\n", dataset.c_str(), size, kbps, mode.c_str());
        }
      }
    }
  }
}

// The 10 Hz scripted drag at 128 kbit/s with a 50 ms round trip, coded and
// raw in one run, then a settle: pictures per second during the drag and the
// PSNR of each request's last picture against the float render of its own
// direction. Policies: one_in_flight (the viewer's until now: the next
// request, with the newest direction, once the previous view is complete;
// the server sizes a coded view's budget from the client's measured rate,
// round trip and the 100 ms frame interval) and, coded, pipelined (the next
// request once StreamClient::next_view_due(): the previous view's remaining
// bytes take about a round trip, and it queues behind them; its budget is
// the whole interval's bytes).
void drag_runs(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s, const std::string& dataset,
               double drag_s, Csv& summary, Csv& events) {
  const double hz = 10, kbps = 128, rtt = 50;
  const int ticks = std::max(1, static_cast<int>(std::lround(drag_s * hz)));
  const auto dir = [&](int k) {
    const double a = 0.35 + k * 3.0 * M_PI / 180;
    return Vec3{std::cos(a), std::sin(a), 0.2};
  };
  std::map<int, Image> renders;
  const auto render_of = [&](int k) -> const Image& {
    auto it = renders.find(k);
    if (it != renders.end()) return it->second;
    ViewParams p = s.params();
    p.direction = dir(k);
    return renders[k] = float_render(*registry, dataset, p);
  };
  struct Run {
    std::string coding, policy;
    double frame_interval_ms;
  };
  // The pipelined drag at the drag's own 100 ms and at 125 ms (8 pictures/s).
  const std::vector<Run> runs = {{"embedded", "pipelined", 100},
                                 {"embedded", "pipelined", 125},
                                 {"embedded", "one_in_flight", 100},
                                 {"raw", "one_in_flight", 100}};
  for (const Run& run : runs) {
    const std::string& coding = run.coding;
    const std::string& policy = run.policy;
    const bool pipelined = policy == "pipelined";
    bench::LoopbackLink link(registry, bench::quiet_server_options(kbps, rtt / 2), std::chrono::milliseconds(60000),
                             dataset);
    Driver d(link.client(), link.server());
    d.capture_images();
    const auto t0 = Clock::now();
    d.set_origin(t0);
    ViewParams p = s.params();
    p.coding = coding;
    p.frame_interval_ms = run.frame_interval_ms;
    p.pipelined = pipelined;
    const auto tick_time = [&](int k) { return t0 + std::chrono::microseconds(static_cast<long>(k * 1e6 / hz)); };
    std::map<uint64_t, int> tick_of;
    int sent_tick = -1;
    uint64_t outstanding = 0;
    const auto give_up = std::chrono::seconds(2);  // the viewer's: a request unanswered for 2 s no longer blocks
    auto outstanding_at = Clock::now();
    for (auto now = Clock::now(); now < tick_time(ticks); now = Clock::now()) {
      const int k = std::min(ticks - 1, static_cast<int>(ms_since(t0) * hz / 1000));
      const bool free = outstanding == 0 || d.completed(outstanding) || (pipelined && link.client().next_view_due()) ||
                        now - outstanding_at > give_up;
      if (free && k != sent_tick) {
        p.direction = dir(k);
        p.interacting = true;
        outstanding = d.send(p, t0);
        outstanding_at = now;
        tick_of[outstanding] = k;
        sent_tick = k;
      }
      d.poll_until(std::min(tick_time(ticks), now + std::chrono::milliseconds(2)));
    }
    const double drag_end_ms = ticks * 1000.0 / hz;
    const int refreshes = d.frames_shown_between(0, drag_end_ms);
    p.direction = dir(ticks - 1);
    p.interacting = false;
    p.pipelined = false;
    const uint64_t settle = d.send(p, t0);
    tick_of[settle] = ticks - 1;
    d.finish(settle, Clock::now() + std::chrono::seconds(60));
    std::vector<double> psnrs, bytes, first;
    int pictures = 0, requests = 0;
    double settle_psnr = NAN;
    for (const RequestLog& r : d.logs()) {
      const int k = tick_of[r.id];
      const Image* img = d.last_image(r.id);
      const double q = img ? db(psnr(*img, render_of(k))) : NAN;
      events.row("%s,%d,%.0f,%.0f,%s,%s,%.0f,%llu,%d,%.1f,%.1f,%.1f,%llu,%.2f", dataset.c_str(), s.size, kbps, rtt,
                 coding.c_str(), policy.c_str(), run.frame_interval_ms,
                 static_cast<unsigned long long>(r.id), k, r.sent_ms, r.first_image_ms, r.done_ms,
                 static_cast<unsigned long long>(r.bytes), q);
      if (!r.interacting) {
        settle_psnr = q;
        continue;
      }
      requests++;
      if (img && r.sent_ms + r.first_image_ms <= drag_end_ms) {
        pictures++;
        psnrs.push_back(q);
        bytes.push_back(static_cast<double>(r.bytes));
        first.push_back(r.first_image_ms);
      }
    }
    const double min_psnr = psnrs.empty() ? NAN : *std::min_element(psnrs.begin(), psnrs.end());
    const RequestLog& st = d.logs().back();
    summary.row("%s,%d,%.0f,%.0f,%s,%s,%.0f,%.0f,%.1f,%d,%d,%.2f,%.2f,%.2f,%.2f,%.0f,%.1f,%.1f,%llu,%.2f",
                dataset.c_str(), s.size, kbps, rtt, coding.c_str(), policy.c_str(), run.frame_interval_ms, hz, drag_end_ms / 1000, requests, pictures, pictures / (drag_end_ms / 1000),
                refreshes / (drag_end_ms / 1000), median(psnrs), min_psnr, median(bytes), median(first), st.done_ms,
                static_cast<unsigned long long>(st.bytes), settle_psnr);
  }
}

void drag_section(const std::shared_ptr<DatasetRegistry>& registry, const Setup& s,
                  const std::vector<std::string>& datasets, double drag_s, const std::string& prefix) {
  Csv summary(prefix, "drag",
              "dataset,size,kbps,rtt_ms,coding,policy,frame_interval_ms,hz,drag_s,requests,pictures,pictures_per_s,"
              "refreshes_per_s,median_psnr_db,min_psnr_db,median_bytes,median_first_image_ms,settle_done_ms,settle_bytes,"
              "settle_psnr_db");
  Csv events(prefix, "drag_events",
             "dataset,size,kbps,rtt_ms,coding,policy,frame_interval_ms,request,tick,sent_ms,first_image_ms,done_ms,bytes,"
             "psnr_db");
  for (const std::string& dataset : datasets) drag_runs(registry, s, dataset, drag_s, summary, events);
}

int run(int argc, char** argv) {
  bool quick = false;
  Setup s;
  s.levels = 3;
  std::string wavelet = wavelet_name(kDefaultWavelet);
  double drag_s = 3.0;
  std::string prefix, tmp = "/tmp", dump, only, data = FWVR_DATA_DIR;
  std::vector<int> coded_sizes;
  uint32_t protocol = kProtocolVersion;
  std::vector<std::string> coded_names;
  CLI::App app{"fwvr-bandwidth-bench: progressive streaming over simulated slow links.", "fwvr-bandwidth-bench"};
  setup_app(app);
  app.add_flag("--quick", quick, "Smoke run: 128^3 phantom, 128^2 views, 1 s drag");
  app.add_option("--phantom", s.phantom, "Phantom size N^3")->check(CLI::Range(8, 512))->default_str("256, 128 with --quick");
  app.add_option("--size", s.size, "View size M")->check(CLI::Range(16, 2048))->default_str("256, 128 with --quick");
  app.add_option("--levels", s.levels, "Wavelet levels J")->check(CLI::Range(1, 8));
  app.add_option("--wavelet", wavelet, "Wavelet: " + join_names(wavelet_names()))
      ->check(checked_by([](const std::string& t) { parse_wavelet(t); }, ""));
  app.add_option("--drag-s", drag_s, "Seconds of simulated drag")->check(kFinite)->check(CLI::Range(0.1, 60.0))
      ->default_str("3, 1 with --quick");
  app.add_option("--csv", prefix, "CSV file prefix (default: stdout)")->type_name("PREFIX");
  app.add_option("--tmp", tmp, "Folder for temporary files")->type_name("DIR");
  app.add_option("--dump", dump, "Write the stage images with this prefix")->type_name("PREFIX");
  app.add_option("--data", data, "Folder of the real volumes of the coded sections (cthead, mr, iguana), "
                 "each skipped with a notice when absent; \"\": none")
      ->type_name("DIR")->default_str("CMake's FWVR_DATA_DIR");
  app.add_option("--dataset", coded_names, "Datasets of the coded sections (repeatable): phantom, cthead "
                 "(cthead_stanford/CThead.nhdr), mr (chris_t1_mr/chris_t1.nii.gz), iguana (iguana_ct/Iguana.nii.gz)")
      ->check(CLI::IsMember(std::vector<std::string>{"phantom", "cthead", "mr", "iguana"}))
      ->default_str("phantom cthead, phantom with --quick");
  app.add_option("--coded-sizes", coded_sizes, "View sizes of the ttq section")->check(CLI::Range(16, 2048))
      ->default_str("256 512, --size with --quick");
  app.add_option("--protocol", protocol, "Protocol version of the ttq section's client (5: a coded view's header "
                 "and first packets leave while the stream is coded; 4: after it)")
      ->check(CLI::Range(3u, kProtocolVersion))->default_str(std::to_string(kProtocolVersion));
  app.add_option("--only", only, "That section alone (coded = ttq + drag)")
      ->check(CLI::IsMember({"resume", "interaction", "rd", "ttq", "drag", "coded"}));
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  if (!app.count("--phantom")) s.phantom = quick ? 128 : 256;
  if (!app.count("--size")) s.size = quick ? 128 : 256;
  if (!app.count("--drag-s")) drag_s = quick ? 1.0 : 3.0;
  if (coded_sizes.empty()) coded_sizes = quick ? std::vector<int>{s.size} : std::vector<int>{256, 512};
  s.wavelet = parse_wavelet(wavelet);

  init_fft();
  std::fprintf(stderr, "phantom %d^3, view %d^2, J = %d, %s%s\n", s.phantom, s.size, s.levels,
               wavelet_name(s.wavelet).c_str(), quick ? " (quick)" : "");
  auto registry = std::make_shared<DatasetRegistry>();
  registry->add("phantom", voxelise_phantom({s.phantom, s.phantom, s.phantom}), SpectrumOptions{});
  const References ref = make_references(s);
  // The coded sections' datasets: --dataset, else the phantom and the CT
  // head (the phantom alone with --quick); a real volume missing from --data
  // is left out with a notice.
  const auto coded_datasets = [&] {
    const std::map<std::string, std::string> files = {{"cthead", "cthead_stanford/CThead.nhdr"},
                                                      {"mr", "chris_t1_mr/chris_t1.nii.gz"},
                                                      {"iguana", "iguana_ct/Iguana.nii.gz"}};
    std::vector<std::string> wanted = coded_names;
    if (wanted.empty()) wanted = quick ? std::vector<std::string>{"phantom"} : std::vector<std::string>{"phantom", "cthead"};
    std::vector<std::string> names;
    for (const std::string& name : wanted) {
      if (name == "phantom") {
        names.push_back(name);
        continue;
      }
      const std::string path = data + "/" + files.at(name);
      if (data.empty() || !std::filesystem::exists(path)) {
        std::fprintf(stderr, "notice: %s missing, %s is left out of the coded sections\n", path.c_str(), name.c_str());
        continue;
      }
      if (!registry->find(name)) registry->add(name, read_volume(path), SpectrumOptions{});
      names.push_back(name);
    }
    return names;
  };

  if (only == "resume") {  // rerun of one section
    resume_section(registry, s, quick, prefix);
    return 0;
  }
  if (only == "ttq" || only == "coded") ttq_section(registry, s, coded_datasets(), coded_sizes, tmp, prefix, protocol);
  if (only == "drag" || only == "coded") drag_section(registry, s, coded_datasets(), drag_s, prefix);
  if (only == "ttq" || only == "drag" || only == "coded") return 0;
  if (only == "interaction") {
    interaction_section(registry, s, drag_s, quick, prefix);
    return 0;
  }
  if (only == "rd") {  // the unshaped-enough 10 Mbit/s stream, then the rate-distortion rows
    rd_section(*registry, s, ref, shaped_view(registry, s, 10000, 0, nullptr), tmp, prefix);
    return 0;
  }
  std::map<std::pair<int, int>, std::vector<StageRecord>> runs;
  links_section(registry, s, ref, quick, prefix, runs);
  if (!dump.empty()) {
    write_image(dump + "/ref_analytic.pfm", ref.analytic);
    write_image(dump + "/ref_smoothed.pfm", ref.smoothed);
    write_image(dump + "/ref_render.pfm", ref.render);
    for (const auto& r : runs.at({10000, 0})) write_image(dump + "/stage" + std::to_string(r.event.stage) + ".pfm", r.image);
  }
  table1_section(registry, s, runs, prefix);
  rd_section(*registry, s, ref, runs.at({10000, 0}), tmp, prefix);
  interaction_section(registry, s, drag_s, quick, prefix);
  resume_section(registry, s, quick, prefix);
  ttq_section(registry, s, coded_datasets(), coded_sizes, tmp, prefix, protocol);
  drag_section(registry, s, coded_datasets(), drag_s, prefix);
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-bandwidth-bench", run, argc, argv); }
