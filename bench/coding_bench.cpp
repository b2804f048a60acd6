// fwvr-coding-bench: rate-distortion of the coded stream (server/band_encoder.h)
// against the raw int16 stream and three image codecs on the same image, and
// the coder's encode / decode times against the slice extraction and a bare
// c2r of the same size, all measured in one run.
//
// Per view (dataset x image size M x direction): the server's float render
// (FVR: extract_slice + c2r, no wavelets) is the reference, mapped to 16 bit
// by its own min and max, t = (v - lo) / (hi - lo) * 65535. PSNR is in those
// 16-bit units over the image's range, 20 log10(65535 / rms). The codecs get
// the rounded 16-bit image as a PGM; fwvr's pictures are mapped by the same
// affine map (not rounded).
//   fwvr_raw      int16 bands, stage by stage (server/quantiser.h)
//   fwvr_coded    every packet end of the coded stream (CodingOptions{}: final_psnr_db 80);
//                 for Haar and spline2 also the stream without detail prediction
//                 (wavelets haar-unpredicted_J3, spline2-unpredicted_J3)
//   jpeg2000      opj_compress -I -r R (9/7 irreversible, 5 levels), several R;
//                 jpeg2000_lossless: opj_compress (5/3 reversible)
//   htj2k         ojph_compress -qstep Q, several Q
//   jpegxl        cjxl -d D, several D
// A codec whose tools are missing is skipped with a notice.
//
// CSV (--out PREFIX): PREFIXcoding_rd.csv (dataset,size,direction,method,
// wavelet,config,bytes,psnr_db) and PREFIXcoding_times.csv (per view and
// wavelet: thread CPU ms of the slice (1 thread; cubic at 20 % padding, the
// bench's own spectrum, and the programs' default method, the tolerance
// rule's choice for the volume: slice_default_ms, default_method), the bare
// M^2 c2r, the encode (the stream's defaults; encode_adaptive_ms and
// stream_bytes_adaptive: the same bands without lazy refinement), the full
// decode, the mean and max decode + refine + c2r per packet refresh, stream bytes, final PSNR, lossless JPEG 2000 bytes, the JPEG 2000
// main + tile header bytes at its lowest rate, OpenJPEG's in-process decode
// of the whole r25 and r6 codestreams; encode_2k_ms: the prefix the session codes for a 2 KB budget; load1:
// the 1-minute load average when the view's timings began, from /proc/loadavg).
// Options: --data DIR (default ../shared/data), --out PREFIX, --quick (CT head
// and phantom at 256^2, one direction), --tmp DIR, --dataset NAME (repeatable:
// only those of cthead, mr, iguana, phantom), --size M (repeatable: only those
// of 256, 512), --no-codecs (fwvr only: no JPEG 2000, HTJ2K, JPEG XL),
// --final-psnr DB (CodingOptions::final_psnr_db, 80), --old-form (the FWC2
// form of before: CodingOptions::zero_block, packed_refinement and
// one_estimator off), --no-prediction (CodingOptions::haar_prediction and
// spline2_prediction off).

#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#if FWVR_HAVE_OPENJP2
#include <openjpeg-2.5/openjpeg.h>  // by its versioned path: ITK ships an older, mangled openjpeg.h on the include path
#endif

#include "bench/csv.h"
#include "client/band_decoder.h"
#include "client/progressive_image.h"
#include "common/cli.h"
#include "common/error.h"
#include "common/geometry.h"
#include "common/image_synthesis.h"
#include "server/phantom.h"
#include "server/volume_io.h"
#include "server/band_encoder.h"
#include "server/coded_view.h"
#include "server/fourier_wavelet_decomposition.h"
#include "server/method_choice.h"
#include "server/quantiser.h"
#include "server/slice_extractor.h"
#include "server/spectrum.h"

namespace {

using namespace fwvr;
namespace fs = std::filesystem;

double load_average() {
  std::ifstream f("/proc/loadavg");
  double l = NAN;
  f >> l;
  return l;
}

double cpu_ms() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

bool have_tool(const char* name) {
  return std::system((std::string("command -v ") + name + " >/dev/null 2>&1").c_str()) == 0;
}

void run_or_throw(const std::string& cmd) {
  const int rc = std::system((cmd + " >/dev/null 2>&1").c_str());
  require(rc == 0, "command failed (" + std::to_string(rc) + "): " + cmd);
}

struct Map16 {
  double lo = 0, hi = 1;
  double operator()(float v) const { return (static_cast<double>(v) - lo) / (hi - lo) * 65535.0; }
};

double psnr16(const std::vector<double>& ref, const std::vector<double>& x) {
  double s = 0;
  for (size_t i = 0; i < ref.size(); ++i) s += (ref[i] - x[i]) * (ref[i] - x[i]);
  const double rms = std::sqrt(s / static_cast<double>(ref.size()));
  return rms > 0 ? std::min(999.0, 20 * std::log10(65535.0 / rms)) : 999.0;
}

std::vector<double> mapped(const Image& img, const Map16& m) {
  std::vector<double> out(img.pixels.size());
  for (size_t i = 0; i < out.size(); ++i) out[i] = m(img.pixels[i]);
  return out;
}

void write_pgm16(const std::string& path, const std::vector<double>& v, int M) {
  std::ofstream f(path, std::ios::binary);
  f << "P5\n" << M << " " << M << "\n65535\n";
  for (double x : v) {
    const long q = std::clamp(std::lround(x), 0L, 65535L);
    const unsigned char b[2] = {static_cast<unsigned char>(q >> 8), static_cast<unsigned char>(q & 0xFF)};
    f.write(reinterpret_cast<const char*>(b), 2);
  }
  require(f.good(), path + ": cannot write");
}

// Reads a P5 PGM of maxval 255 or 65535, scaled to 0..65535.
std::vector<double> read_pgm(const std::string& path, int M) {
  std::ifstream f(path, std::ios::binary);
  // Header tokens, skipping '#' comments (OpenJPEG writes one).
  auto token = [&]() {
    std::string t;
    while (f >> t && t[0] == '#') std::getline(f, t);
    return t;
  };
  const std::string magic = token();
  const int w = std::atoi(token().c_str()), h = std::atoi(token().c_str()), maxval = std::atoi(token().c_str());
  f.get();
  require(magic == "P5" && w == M && h == M && (maxval == 255 || maxval == 65535), path + ": unexpected PGM");
  std::vector<double> out(static_cast<size_t>(M) * M);
  for (double& x : out) {
    if (maxval == 255) {
      x = f.get() * 65535.0 / 255.0;
    } else {
      const int a = f.get(), b = f.get();
      x = (a << 8) | b;
    }
  }
  require(f.good(), path + ": short PGM");
  return out;
}

// Bytes before the first SOD marker (FF 93): the main header and the first tile-part header.
long j2k_header_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  const std::string b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  for (size_t i = 0; i + 1 < b.size(); ++i)
    if (static_cast<unsigned char>(b[i]) == 0xFF && static_cast<unsigned char>(b[i + 1]) == 0x93)
      return static_cast<long>(i + 2);
  return -1;
}

// In-process OpenJPEG decode of a whole codestream from memory (what a
// client would run on every refresh: OpenJPEG decodes a codestream from its
// start, it cannot continue a previous decode). Returns thread CPU ms, best of 3.
struct MemoryStream {
  const std::string* bytes;
  size_t pos = 0;
};

double openjpeg_decode_ms(const std::string& path) {
#if !FWVR_HAVE_OPENJP2
  (void)path;
  return NAN;
#else
  std::ifstream f(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  double best = 1e300;
  for (int rep = 0; rep < 3; ++rep) {
    const double t0 = cpu_ms();
    MemoryStream ms{&bytes, 0};
    opj_stream_t* stream = opj_stream_create(1 << 16, OPJ_TRUE);
    opj_stream_set_user_data(stream, &ms, nullptr);
    opj_stream_set_user_data_length(stream, bytes.size());
    opj_stream_set_read_function(stream, [](void* buf, OPJ_SIZE_T n, void* user) -> OPJ_SIZE_T {
      auto* m = static_cast<MemoryStream*>(user);
      const size_t left = m->bytes->size() - m->pos;
      if (left == 0) return static_cast<OPJ_SIZE_T>(-1);
      const size_t k = std::min<size_t>(n, left);
      std::memcpy(buf, m->bytes->data() + m->pos, k);
      m->pos += k;
      return k;
    });
    opj_stream_set_skip_function(stream, [](OPJ_OFF_T n, void* user) -> OPJ_OFF_T {
      auto* m = static_cast<MemoryStream*>(user);
      const OPJ_OFF_T k = std::min<OPJ_OFF_T>(n, static_cast<OPJ_OFF_T>(m->bytes->size() - m->pos));
      m->pos += static_cast<size_t>(k);
      return k;
    });
    opj_stream_set_seek_function(stream, [](OPJ_OFF_T n, void* user) -> OPJ_BOOL {
      auto* m = static_cast<MemoryStream*>(user);
      if (n < 0 || static_cast<size_t>(n) > m->bytes->size()) return OPJ_FALSE;
      m->pos = static_cast<size_t>(n);
      return OPJ_TRUE;
    });
    opj_codec_t* codec = opj_create_decompress(OPJ_CODEC_J2K);
    opj_dparameters_t params;
    opj_set_default_decoder_parameters(&params);
    opj_setup_decoder(codec, &params);
    opj_image_t* image = nullptr;
    const bool ok = opj_read_header(stream, codec, &image) && opj_decode(codec, stream, image) &&
                    opj_end_decompress(codec, stream);
    if (image) opj_image_destroy(image);
    opj_destroy_codec(codec);
    opj_stream_destroy(stream);
    require(ok, path + ": OpenJPEG could not decode it");
    best = std::min(best, cpu_ms() - t0);
  }
  return best;
#endif
}

struct Csvs {
  CsvFile rd;
  CsvFile times;
};

struct ViewSpec {
  std::string dataset;
  const Spectrum* spectrum;
  const Spectrum* default_spectrum;  // the programs' default method for this volume
  std::string default_method;
  double fov;  // world units across
  int size;
  Vec3 direction;
  std::string dir_name;
};

void bench_view(const ViewSpec& v, Csvs& out, const std::string& tmp, bool codecs, const CodingOptions& coding) {
  const int M = v.size;
  const double load1 = load_average();
  SliceRequest request{make_view_basis(v.direction), M, v.fov / M, v.spectrum->options().kernel};
  // Slice on one thread (the speed target's reference), timed in CPU time.
  double slice_ms = 1e300;
  HalfSpectrum a0;
  for (int rep = 0; rep < 3; ++rep) {
    const double t0 = cpu_ms();
    a0 = extract_slice(*v.spectrum, request, 1);
    slice_ms = std::min(slice_ms, cpu_ms() - t0);
  }
  double slice_default_ms = 1e300;
  {
    SliceRequest d = request;
    d.kernel = v.default_spectrum->options().kernel;
    for (int rep = 0; rep < 3; ++rep) {
      const double t0 = cpu_ms();
      const HalfSpectrum x = extract_slice(*v.default_spectrum, d, 1);
      slice_default_ms = std::min(slice_default_ms, cpu_ms() - t0);
    }
  }
  ImageSynthesiser synth(M);
  double c2r_ms = 1e300;
  Image render;
  for (int rep = 0; rep < 3; ++rep) {
    const double t0 = cpu_ms();
    render = synth.synthesise(a0);
    c2r_ms = std::min(c2r_ms, cpu_ms() - t0);
  }
  Map16 map;
  const auto [lo, hi] = std::minmax_element(render.pixels.begin(), render.pixels.end());
  map.lo = *lo;
  map.hi = *hi;
  const std::vector<double> ref = mapped(render, map);
  auto row = [&](const char* method, const std::string& wavelet, const std::string& config, double bytes,
                 double db) {
    out.rd.row("%s,%d,%s,%s,%s,%s,%.0f,%.3f", v.dataset.c_str(), M, v.dir_name.c_str(), method, wavelet.c_str(),
               config.c_str(), bytes, db);
  };

  // Image codecs on the 16-bit image.
  const std::string base = tmp + "/fwvr_coding_" + std::to_string(::getpid());
  write_pgm16(base + ".pgm", ref, M);
  long lossless = -1, header = -1;
  double opj_decode_r25 = NAN, opj_decode_r6 = NAN;
  if (codecs && have_tool("opj_compress") && have_tool("opj_decompress")) {
    run_or_throw("opj_compress -i " + base + ".pgm -o " + base + ".j2k");
    lossless = static_cast<long>(fs::file_size(base + ".j2k"));
    run_or_throw("opj_decompress -i " + base + ".j2k -o " + base + "_d.pgm");
    row("jpeg2000_lossless", "", "53", static_cast<double>(lossless), psnr16(ref, read_pgm(base + "_d.pgm", M)));
    for (int r : {3000, 1500, 800, 400, 200, 100, 50, 25, 12, 6, 3}) {
      run_or_throw("opj_compress -I -r " + std::to_string(r) + " -i " + base + ".pgm -o " + base + ".j2k");
      if (header < 0) header = j2k_header_bytes(base + ".j2k");
      if (r == 25) opj_decode_r25 = openjpeg_decode_ms(base + ".j2k");
      if (r == 6) opj_decode_r6 = openjpeg_decode_ms(base + ".j2k");
      run_or_throw("opj_decompress -i " + base + ".j2k -o " + base + "_d.pgm");
      row("jpeg2000", "", "r" + std::to_string(r), static_cast<double>(fs::file_size(base + ".j2k")),
          psnr16(ref, read_pgm(base + "_d.pgm", M)));
    }
  } else {
    std::fprintf(stderr, "notice: opj_compress/opj_decompress missing (libopenjp2-tools): JPEG 2000 skipped\n");
  }
  if (!codecs) {
  } else if (have_tool("ojph_compress") && have_tool("ojph_expand")) {
    for (const char* q : {"0.2", "0.1", "0.05", "0.02", "0.01", "0.005", "0.002", "0.001", "0.0005", "0.0002",
                          "0.0001", "0.00005"}) {
      run_or_throw(std::string("ojph_compress -qstep ") + q + " -i " + base + ".pgm -o " + base + ".j2c");
      run_or_throw("ojph_expand -i " + base + ".j2c -o " + base + "_d.pgm");
      row("htj2k", "", std::string("q") + q, static_cast<double>(fs::file_size(base + ".j2c")),
          psnr16(ref, read_pgm(base + "_d.pgm", M)));
    }
  } else {
    std::fprintf(stderr, "notice: ojph_compress/ojph_expand missing (openjph-tools): HTJ2K skipped\n");
  }
  if (!codecs) {
  } else if (have_tool("cjxl") && have_tool("djxl")) {
    for (const char* d : {"10", "5", "2.5", "1.2", "0.6", "0.3", "0.15", "0.07", "0.03"}) {
      run_or_throw(std::string("cjxl -d ") + d + " " + base + ".pgm " + base + ".jxl");
      run_or_throw("djxl " + base + ".jxl " + base + "_d.pgm");
      row("jpegxl", "", std::string("d") + d, static_cast<double>(fs::file_size(base + ".jxl")),
          psnr16(ref, read_pgm(base + "_d.pgm", M)));
    }
  } else {
    std::fprintf(stderr, "notice: cjxl/djxl missing (libjxl-tools): JPEG XL skipped\n");
  }
  for (const char* s : {".pgm", ".j2k", ".j2c", ".jxl", "_d.pgm"}) fs::remove(base + s);

  for (Wavelet w : {Wavelet::kHaar, Wavelet::kSpline2, Wavelet::kCdf97}) {
    const int J = std::min(3, max_levels(w, M));
    const FilterBank& bank = *shared_filter_bank(w, M);
    const WaveletBands bands = fourier_wavelet_decompose(a0, bank, J);
    const std::string wn = wavelet_name(w) + "_J" + std::to_string(J);

    // Raw stream, stage by stage.
    {
      ProgressiveImage img(bank, J);
      double bytes = 0;
      auto add = [&](int level, BandKind kind) {
        const HalfSpectrum& b = kind == BandKind::kApproximation ? bands.approximation
                                                                 : bands.details[level - 1][static_cast<int>(kind) - 1];
        const QuantisedBand q = quantise_band(b, level, kind);
        bytes += 2.0 * q.values.size();
        img.add(q);
      };
      add(J, BandKind::kApproximation);
      row("fwvr_raw", wn, "stage0", bytes, psnr16(ref, mapped(img.image(), map)));
      for (int j = J; j >= 1; --j) {
        for (int k = 1; k <= 3; ++k) add(j, static_cast<BandKind>(k));
        row("fwvr_raw", wn, "stage" + std::to_string(J + 1 - j), bytes, psnr16(ref, mapped(img.image(), map)));
      }
    }

    // Coded stream: encode (best of 3, CPU), then a refresh after every packet.
    double encode_ms = 1e300;
    EncodedView e;
    for (int rep = 0; rep < 3; ++rep) {
      const double t0 = cpu_ms();
      e = encode_view(bands, bank, coding);
      encode_ms = std::min(encode_ms, cpu_ms() - t0);
    }
    double encode_adaptive_ms = 1e300;
    size_t adaptive_bytes = 0;
    for (int rep = 0; rep < 3; ++rep) {
      CodingOptions adaptive = coding;
      adaptive.lazy_refinement = false;
      const double t0 = cpu_ms();
      const EncodedView a = encode_view(bands, bank, adaptive);
      encode_adaptive_ms = std::min(encode_adaptive_ms, cpu_ms() - t0);
      adaptive_bytes = a.stream.size();
    }
    double full_decode_ms = 1e300;
    for (int rep = 0; rep < 3; ++rep) {
      const double t0 = cpu_ms();
      BandDecoder d(e.layout);
      d.feed(0, e.stream, e.layout.total_steps());
      full_decode_ms = std::min(full_decode_ms, cpu_ms() - t0);
    }
    // Prefixes shorter than the first packet (a decoder can stop at any step).
    for (uint64_t cut : {48, 96, 160, 240, 360, 480}) {
      if (cut >= e.packets.front().length) break;
      uint64_t steps = 0;
      double est = 0;
      for (const RateMark& m : e.marks)
        if (m.bytes <= cut) steps = m.steps, est = e.psnr_db(m);
      BandDecoder pd(e.layout);
      pd.feed(0, std::span<const uint8_t>(e.stream).first(cut), steps);
      ProgressiveImage pi(bank, J);
      pd.refine(pi);
      row("fwvr_coded", wn, "est" + std::to_string(est), static_cast<double>(cut), psnr16(ref, mapped(pi.image(), map)));
    }
    BandDecoder d(e.layout);
    ProgressiveImage img(bank, J, FftEffort::kEstimate);
    double refresh_sum = 0, refresh_max = 0, final_db = 0;
    for (const CodedPacket& p : e.packets) {
      const double t0 = cpu_ms();
      d.feed(p.offset, e.payload(p), p.steps);
      d.refine(img);
      const Image pic = img.image();
      const double t = cpu_ms() - t0;
      refresh_sum += t;
      refresh_max = std::max(refresh_max, t);
      final_db = psnr16(ref, mapped(pic, map));
      row("fwvr_coded", wn, "est" + std::to_string(p.psnr_db), static_cast<double>(p.offset + p.length), final_db);
    }
    // Haar and spline2: the same bands without detail prediction (kV6), for
    // the comparison in the same run (rows of wavelet <w>-unpredicted_J<J>).
    if (coding.predicts(w)) {
      CodingOptions plain = coding;
      plain.haar_prediction = plain.spline2_prediction = false;
      const EncodedView e6 = encode_view(bands, bank, plain);
      BandDecoder d6(e6.layout);
      ProgressiveImage img6(bank, J, FftEffort::kEstimate);
      for (const CodedPacket& p : e6.packets) {
        d6.feed(p.offset, e6.payload(p), p.steps);
        d6.refine(img6);
        row("fwvr_coded", wavelet_name(w) + "-unpredicted_J" + std::to_string(J), "est" + std::to_string(p.psnr_db),
            static_cast<double>(p.offset + p.length), psnr16(ref, mapped(img6.image(), map)));
      }
    }
    // What the session codes for an interacting request with a 2 KB budget:
    // the prefix prefix_bytes_for(0, 2048) (server/coded_view.h).
    double encode_2k_ms = 1e300;
    for (int rep = 0; rep < 3; ++rep) {
      CodingOptions small = coding;
      small.code_bytes = prefix_bytes_for(0, 2048);
      const double t0 = cpu_ms();
      const EncodedView cut = encode_view(bands, bank, small);
      encode_2k_ms = std::min(encode_2k_ms, cpu_ms() - t0);
    }
    out.times.row("%s,%d,%s,%s,%.3f,%.3f,%s,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%zu,%zu,%zu,%.2f,%ld,%ld,%.3f,%.3f,%.2f",
                  v.dataset.c_str(), M, v.dir_name.c_str(), wn.c_str(), slice_ms, slice_default_ms,
                  v.default_method.c_str(), c2r_ms, encode_ms, encode_adaptive_ms, encode_2k_ms, full_decode_ms,
                  refresh_sum / std::max<size_t>(1, e.packets.size()), refresh_max, e.packets.size(),
                  e.stream.size(), adaptive_bytes, final_db, lossless, header, opj_decode_r25, opj_decode_r6, load1);
  }
  std::fprintf(stderr, "%s %d %s done\n", v.dataset.c_str(), M, v.dir_name.c_str());
}

int run(int argc, char** argv) {
  std::string data = "../shared/data", prefix, tmp = fs::temp_directory_path().string();
  bool quick = false, no_codecs = false, old_form = false, no_prediction = false;
  CodingOptions coding;
  std::vector<std::string> only_datasets;
  std::vector<int> only_sizes;
  CLI::App app{"fwvr-coding-bench: coded stream rate-distortion against raw, JPEG 2000, HTJ2K and JPEG XL.",
               "fwvr-coding-bench"};
  setup_app(app);
  app.add_option("--data", data, "Folder with the real volumes")->type_name("DIR");
  app.add_option("--out", prefix, "CSV file prefix (default: stdout)")->type_name("PREFIX");
  app.add_option("--tmp", tmp, "Folder for the codecs' files")->type_name("DIR");
  app.add_flag("--quick", quick, "Smoke run");
  app.add_option("--dataset", only_datasets, "Only this dataset (cthead, mr, iguana, phantom; repeatable)")
      ->check(CLI::IsMember(std::vector<std::string>{"cthead", "mr", "iguana", "phantom"}));
  app.add_option("--size", only_sizes, "Only this image size (256, 512; repeatable)")
      ->check(CLI::IsMember(std::vector<int>{256, 512}));
  app.add_flag("--no-codecs", no_codecs, "fwvr only (no JPEG 2000, HTJ2K, JPEG XL)");
  app.add_option("--final-psnr", coding.final_psnr_db, "Coded: CodingOptions::final_psnr_db (default 80)")
      ->check(CLI::Range(1.0, 200.0));
  app.add_flag("--old-form", old_form,
               "Coded: the FWC2 form of before (no zero-block cleanup, packed refinement or one estimator)");
  app.add_flag("--no-prediction", no_prediction,
               "Coded: Haar and spline2 views without detail prediction (the v6 form)");
  if (const auto code = parse_command_line(app, argc, argv)) return *code;
  if (old_form) coding.zero_block = coding.packed_refinement = coding.one_estimator = false;
  if (no_prediction) coding.haar_prediction = coding.spline2_prediction = false;

  const auto path = [&](const char* name) { return prefix.empty() ? std::string() : prefix + name; };
  Csvs out{{path("coding_rd.csv"), "dataset,size,direction,method,wavelet,config,bytes,psnr_db"},
           {path("coding_times.csv"),
            "dataset,size,direction,wavelet,slice_ms,slice_default_ms,default_method,c2r_ms,encode_ms,"
            "encode_adaptive_ms,encode_2k_ms,decode_full_ms,refresh_mean_ms,refresh_max_ms,packets,stream_bytes,"
            "stream_bytes_adaptive,final_psnr_db,j2k_lossless_bytes,j2k_header_bytes,opj_decode_r25_ms,"
            "opj_decode_r6_ms,load1"}};

  struct Source {
    std::string name, path;
  };
  std::vector<Source> sources = {{"cthead", data + "/cthead_stanford/CThead.nhdr"},
                                 {"mr", data + "/chris_t1_mr/chris_t1.nii.gz"},
                                 {"iguana", data + "/iguana_ct/Iguana.nii.gz"},
                                 {"phantom", ""}};
  if (quick) sources = {sources[0], sources[3]};
  if (!only_datasets.empty())
    std::erase_if(sources, [&](const Source& s) {
      return std::find(only_datasets.begin(), only_datasets.end(), s.name) == only_datasets.end();
    });
  const std::vector<std::pair<std::string, Vec3>> directions =
      quick ? std::vector<std::pair<std::string, Vec3>>{{"oblique", {1, 0.3, 0.2}}}
            : std::vector<std::pair<std::string, Vec3>>{{"x", {1, 0, 0}}, {"oblique", {1, 0.3, 0.2}},
                                                        {"diagonal", {1, 1, 1}}};
  const std::vector<int> sizes =
      !only_sizes.empty() ? only_sizes : quick ? std::vector<int>{256} : std::vector<int>{256, 512};
  for (const Source& s : sources) {
    Volume vol;
    if (s.path.empty()) {
      vol = voxelise_phantom({256, 256, 256});
    } else {
      if (!fs::exists(s.path)) {
        std::fprintf(stderr, "notice: %s missing, %s skipped\n", s.path.c_str(), s.name.c_str());
        continue;
      }
      vol = read_volume(s.path);
    }
    SpectrumOptions so;
    so.threads = 2;
    const Spectrum spectrum = Spectrum::build(vol, so);
    // The programs' default method (fwvr-server, fwvr-render without method flags).
    SpectrumOptions dso = so;
    MethodOptions mo;
    mo.tolerance = kDefaultTolerance;
    const MethodChoice choice = resolve_method(vol, mo, dso);
    const Spectrum default_spectrum = Spectrum::build(vol, dso);
    char method[64];
    std::snprintf(method, sizeof method, "%s@%.2f", kernel_name(choice.kernel).c_str(), choice.pad);
    std::fprintf(stderr, "%s: default method %s\n", s.name.c_str(), describe(choice).c_str());
    const double fov = std::max({vol.dims[0], vol.dims[1], vol.dims[2]}) * finest_spacing(vol.spacing);
    for (int M : sizes)
      for (const auto& [dn, d] : directions)
        bench_view({s.name, &spectrum, &default_spectrum, method, fov, M, d, dn}, out, tmp, !no_codecs, coding);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return fwvr::run_program("fwvr-coding-bench", run, argc, argv); }
