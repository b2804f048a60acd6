#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <unistd.h>
#include <png.h>

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/image_io.h"

using namespace fwvr;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

using fwvr::testing::Bytes;
using fwvr::testing::error_of;
using fwvr::testing::read_file;
using fwvr::testing::TempDir;
using fwvr::testing::write_file;

namespace {

Bytes text(const std::string& s) { return Bytes(s.begin(), s.end()); }

// Pixel values chosen to show any loss: random values over many binades,
// negative zero, a denormal, infinities and the largest float.
Image awkward_image(int w, int h) {
  Image img(w, h);
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> mant(-1.f, 1.f);
  std::uniform_int_distribution<int> expo(-30, 30);
  for (float& p : img.pixels) p = std::ldexp(mant(rng), expo(rng));
  img.pixels[0] = -0.f;
  img.pixels[1] = std::numeric_limits<float>::denorm_min();
  img.pixels[2] = std::numeric_limits<float>::infinity();
  img.pixels[3] = -std::numeric_limits<float>::infinity();
  img.pixels[4] = std::numeric_limits<float>::max();
  return img;
}

bool bit_equal(const Image& a, const Image& b) {
  return a.width == b.width && a.height == b.height && a.pixels.size() == b.pixels.size() &&
         std::memcmp(a.pixels.data(), b.pixels.data(), a.pixels.size() * sizeof(float)) == 0;
}

// The PNG as libpng reads it back, untransformed: IHDR fields, whether a
// gamma or colour chunk is present, and the samples (16-bit big-endian or
// 8-bit, as stored). error is non-empty when libpng refused the file.
struct DecodedPng {
  std::uint32_t width = 0, height = 0;
  int bit_depth = 0, colour_type = -1, compression = -1, filter = -1, interlace = -1;
  bool colour_chunks = false;  // gAMA, sRGB, iCCP or cHRM
  std::vector<std::uint16_t> samples;
  std::string error;
  std::uint16_t at(std::uint32_t c, std::uint32_t r) const { return samples[r * width + c]; }
};

void on_read_error(png_structp png, png_const_charp message) {
  static_cast<DecodedPng*>(png_get_error_ptr(png))->error = message;
  png_longjmp(png, 1);
}

// libpng longjmps out on error: the C++ objects touched after setjmp are the
// caller's (out, rows) and survive the jump.
void read_png_into(std::FILE* file, DecodedPng& out, std::vector<png_bytep>& rows) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &out, on_read_error, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return;
  }
  png_init_io(png, file);
  png_read_png(png, info, PNG_TRANSFORM_IDENTITY, nullptr);
  out.width = png_get_image_width(png, info);
  out.height = png_get_image_height(png, info);
  out.bit_depth = png_get_bit_depth(png, info);
  out.colour_type = png_get_color_type(png, info);
  out.compression = png_get_compression_type(png, info);
  out.filter = png_get_filter_type(png, info);
  out.interlace = png_get_interlace_type(png, info);
  out.colour_chunks = png_get_valid(png, info, PNG_INFO_gAMA | PNG_INFO_sRGB | PNG_INFO_iCCP | PNG_INFO_cHRM) != 0;
  const png_bytepp row_pointers = png_get_rows(png, info);
  rows.assign(row_pointers, row_pointers + out.height);
  for (std::uint32_t r = 0; r < out.height; ++r)
    for (std::uint32_t c = 0; c < out.width; ++c)
      out.samples.push_back(out.bit_depth == 16
                                ? static_cast<std::uint16_t>((rows[r][2 * c] << 8) | rows[r][2 * c + 1])
                                : std::uint16_t{rows[r][c]});
  png_destroy_read_struct(&png, &info, nullptr);
}

DecodedPng decode_png(const std::string& path) {
  DecodedPng png;
  std::vector<png_bytep> rows;
  std::FILE* file = std::fopen(path.c_str(), "rb");
  REQUIRE(file != nullptr);
  read_png_into(file, png, rows);
  std::fclose(file);
  INFO(path << ": " << png.error);
  REQUIRE(png.error.empty());
  REQUIRE(png.samples.size() == std::size_t{png.width} * png.height);
  return png;
}

// The window's map written out again, independently of the writer:
// round(clamp((x - lo) / (hi - lo), 0, 1) * (2^bits - 1)), inverted if asked,
// NaN as black (white inverted).
std::uint16_t expected_sample(float x, const PngWindow& w) {
  const double max = w.bits == 16 ? 65535.0 : 255.0;
  double t = std::isnan(x) ? 0.0 : (static_cast<double>(x) - w.lo) / (static_cast<double>(w.hi) - w.lo);
  t = std::min(1.0, std::max(0.0, t));
  if (w.invert) t = 1.0 - t;
  return static_cast<std::uint16_t>(std::floor(t * max + 0.5));
}

}  // namespace

TEST_CASE("EXR round trip is bit-exact, one FLOAT channel Y, ZIP", "[image_io]") {
  TempDir tmp("fwvr_image_io", "exr");
  const Image img = awkward_image(33, 17);
  const std::string path = tmp / "img.exr";
  write_image(path, img);
  CHECK(bit_equal(read_image(path), img));

  Imf::InputFile file(path.c_str());
  CHECK(file.header().compression() == Imf::ZIP_COMPRESSION);
  const Imf::ChannelList& channels = file.header().channels();
  int count = 0;
  for (auto it = channels.begin(); it != channels.end(); ++it) ++count;
  CHECK(count == 1);
  REQUIRE(channels.findChannel("Y") != nullptr);
  CHECK(channels.findChannel("Y")->type == Imf::FLOAT);
  const Imath::Box2i dw = file.header().dataWindow();
  CHECK(dw.min.x == 0);
  CHECK(dw.min.y == 0);
  CHECK(dw.max.x == 32);
  CHECK(dw.max.y == 16);

  // Upper-case extension, 1x1.
  Image one(1, 1);
  one.pixels[0] = 42.5f;
  write_image(tmp / "ONE.EXR", one);
  CHECK(bit_equal(read_image(tmp / "ONE.EXR"), one));
}

TEST_CASE("PFM is greyscale Pf, little-endian, bottom row first", "[image_io]") {
  TempDir tmp("fwvr_image_io", "pfm");
  Image img(3, 2);
  img.pixels = {1.f, 2.f, 3.f,    // row 0 (top)
                4.f, 5.f, -6.5f};  // row 1 (bottom)
  const std::string path = tmp / "img.pfm";
  write_image(path, img);
  const Bytes bytes = read_file(path);
  const std::string header = "Pf\n3 2\n-1\n";
  REQUIRE(bytes.size() == header.size() + 6 * 4);
  CHECK(std::string(bytes.begin(), bytes.begin() + static_cast<long>(header.size())) == header);
  auto file_float = [&](int i) {  // little-endian decoding, independent of the host
    const unsigned char* p = &bytes[header.size() + 4 * static_cast<std::size_t>(i)];
    const std::uint32_t u = std::uint32_t{p[0]} | (std::uint32_t{p[1]} << 8) | (std::uint32_t{p[2]} << 16) |
                            (std::uint32_t{p[3]} << 24);
    float f;
    std::memcpy(&f, &u, 4);
    return f;
  };
  const float expected[6] = {4.f, 5.f, -6.5f, 1.f, 2.f, 3.f};  // bottom row is stored first
  for (int i = 0; i < 6; ++i) CHECK(file_float(i) == expected[i]);
  CHECK(bit_equal(read_image(path), img));

  const Image big = awkward_image(40, 31);
  write_image(tmp / "big.pfm", big);
  CHECK(bit_equal(read_image(tmp / "big.pfm"), big));

  // A big-endian PFM (positive scale) from another writer, CRLF-free but
  // with a space-separated header and scale 1.0.
  Bytes be = text("Pf 2 1 1.0\n");
  for (float f : {0.25f, -8.f}) {
    unsigned char b[4];
    std::memcpy(b, &f, 4);
    be.insert(be.end(), {b[3], b[2], b[1], b[0]});
  }
  write_file(tmp / "be.pfm", be);
  const Image r = read_image(tmp / "be.pfm");
  REQUIRE(r.width == 2);
  REQUIRE(r.height == 1);
  CHECK(r.pixels == std::vector<float>{0.25f, -8.f});
}

TEST_CASE("bad PFM files", "[image_io][errors]") {
  TempDir tmp("fwvr_image_io", "pfm_bad");
  const Bytes good_header = text("Pf\n3 2\n-1\n");
  Bytes good = good_header;
  good.resize(good_header.size() + 24, 0);
  auto bad = [&](const std::string& name, const Bytes& bytes, const std::string& what) {
    const std::string path = tmp / name;
    write_file(path, bytes);
    const std::string msg = error_of([&] { read_image(path); });
    INFO(name << " -> " << msg);
    CHECK_THAT(msg, Contains(name));
    CHECK_THAT(msg, Contains(what));
  };
  bad("truncated.pfm", Bytes(good.begin(), good.end() - 1), "truncated");
  bad("header_only.pfm", good_header, "truncated");
  Bytes trailing = good;
  trailing.push_back(0);
  bad("trailing.pfm", trailing, "after the data");
  bad("p5.pfm", text("P5\n3 2\n255\n"), "signature");
  bad("colour.pfm", text("PF\n3 2\n-1\n"), "colour");
  bad("empty.pfm", {}, "signature");
  bad("width.pfm", text("Pf\nx 2\n-1\n"), "width");
  bad("negative.pfm", text("Pf\n-3 2\n-1\n"), "width");
  bad("zero.pfm", text("Pf\n0 2\n-1\n"), "size");
  bad("huge.pfm", text("Pf\n100000 100000\n-1\n"), "size");
  bad("scale0.pfm", text("Pf\n3 2\n0\n"), "scale");
  bad("scalex.pfm", text("Pf\n3 2\nabc\n"), "scale");
  bad("noterm.pfm", text("Pf\n3 2\n-1"), "terminated");
  CHECK_THAT(error_of([&] { read_image(tmp / "missing.pfm"); }), Contains("missing.pfm: no such file"));
}

TEST_CASE("PNG: 16-bit grey read back by libpng, window, clamping and inversion", "[image_io]") {
  TempDir tmp("fwvr_image_io", "png");
  Image img(5, 3);
  // Window [10, 20]: below -> 0, lo -> 0, middle -> 32768 (32767.5 rounds up),
  // hi -> 65535, above -> 65535, NaN -> 0.
  img.pixels = {5.f, 10.f, 15.f, 20.f, 30.f,
                12.5f, 17.5f, std::nanf(""), 10.f, 20.f,
                11.f, 11.f, 11.f, 11.f, 11.f};
  const std::string path = tmp / "img.png";
  write_image(path, img, PngWindow{10.f, 20.f, false});
  DecodedPng png = decode_png(path);
  CHECK_FALSE(png.colour_chunks);  // the samples are the window's linear map, no gamma to apply
  CHECK(png.width == 5);
  CHECK(png.height == 3);
  CHECK(png.bit_depth == 16);
  CHECK(png.colour_type == 0);
  CHECK(png.compression == 0);
  CHECK(png.filter == 0);
  CHECK(png.interlace == 0);
  CHECK(png.at(0, 0) == 0);
  CHECK(png.at(1, 0) == 0);
  CHECK(png.at(2, 0) == 32768);
  CHECK(png.at(3, 0) == 65535);
  CHECK(png.at(4, 0) == 65535);
  CHECK(png.at(0, 1) == 16384);  // 0.25 * 65535 = 16383.75
  CHECK(png.at(1, 1) == 49151);  // 0.75 * 65535 = 49151.25
  CHECK(png.at(2, 1) == 0);      // NaN
  CHECK(png.at(0, 2) == 6554);   // 0.1 * 65535 = 6553.5 (row 2 is the bottom row: top-first order)

  write_image(tmp / "inv.png", img, PngWindow{10.f, 20.f, true});
  png = decode_png(tmp / "inv.png");
  CHECK(png.at(1, 0) == 65535);
  CHECK(png.at(3, 0) == 0);
  CHECK(png.at(2, 1) == 65535);  // NaN shows white when inverted
  CHECK(png.at(0, 1) == 65535 - 16384);

  // Auto window: min -> 0, max -> 65535 over the finite pixels.
  Image ramp(64, 40);
  for (std::size_t i = 0; i < ramp.pixels.size(); ++i) ramp.pixels[i] = -3.f + 0.01f * static_cast<float>(i);
  ramp.pixels[7] = std::numeric_limits<float>::infinity();  // ignored by the window, clamped to white
  write_image(tmp / "auto.png", ramp);
  png = decode_png(tmp / "auto.png");
  CHECK(png.width == 64);
  CHECK(png.height == 40);
  CHECK(png.at(0, 0) == 0);
  CHECK(png.at(63, 39) == 65535);
  CHECK(png.at(7, 0) == 65535);
  const PngWindow w = auto_window(ramp);
  CHECK(w.lo == -3.f);
  CHECK(w.hi == ramp.pixels.back());
  // A constant image is black, not a division by zero.
  Image flat(4, 4);
  for (float& p : flat.pixels) p = 2.f;
  write_image(tmp / "flat.png", flat);
  png = decode_png(tmp / "flat.png");
  for (std::uint16_t s : png.samples) CHECK(s == 0);
}

TEST_CASE("PNG samples are bit-exact against the claimed window, 16-bit and 8-bit", "[image_io]") {
  TempDir tmp("fwvr_image_io", "png_exact");
  // Values over and beyond the window, with NaN and infinities among them.
  Image img(97, 61);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> value(-40.f, 140.f);
  for (float& p : img.pixels) p = value(rng);
  img.pixels[3] = std::nanf("");
  img.pixels[4] = std::numeric_limits<float>::infinity();
  img.pixels[5] = -std::numeric_limits<float>::infinity();
  for (const int bits : {16, 8})
    for (const bool invert : {false, true}) {
      const PngWindow window{-12.5f, 103.25f, invert, bits};
      const std::string path = tmp / ("w" + std::to_string(bits) + (invert ? "i" : "") + ".png");
      write_image(path, img, window);
      const DecodedPng png = decode_png(path);
      INFO("bits " << bits << " invert " << invert);
      CHECK(png.bit_depth == bits);
      CHECK(png.colour_type == PNG_COLOR_TYPE_GRAY);
      CHECK(png.width == 97);
      CHECK(png.height == 61);
      std::size_t wrong = 0;
      for (std::size_t i = 0; i < img.pixels.size(); ++i) wrong += png.samples[i] != expected_sample(img.pixels[i], window);
      CHECK(wrong == 0);
      CHECK(png.samples[4] == (invert ? 0 : (1 << bits) - 1));
    }
  // 8 bits of display grey g / 255 through the window [0, 1] come back as g
  // (the viewer's screenshot: the bytes as shown).
  Image grey(256, 1);
  for (int g = 0; g < 256; ++g) grey.pixels[static_cast<std::size_t>(g)] = static_cast<float>(g) / 255.f;
  write_image(tmp / "grey.png", grey, PngWindow{0.f, 1.f, false, 8});
  const DecodedPng png = decode_png(tmp / "grey.png");
  REQUIRE(png.bit_depth == 8);
  for (std::uint16_t g = 0; g < 256; ++g) CHECK(png.samples[g] == g);
}

TEST_CASE("image write and read errors name the file", "[image_io][errors]") {
  TempDir tmp("fwvr_image_io", "errors");
  const Image img(4, 3);
  auto check = [](const std::string& msg, const std::string& name, const std::string& what) {
    INFO(msg);
    CHECK_THAT(msg, Contains(name));
    CHECK_THAT(msg, Contains(what));
  };
  check(error_of([&] { write_image(tmp / "img.tiff", img); }), "img.tiff", "unknown image file extension");
  check(error_of([&] { write_image(tmp / "noext", img); }), "noext", "unknown image file extension");
  check(error_of([&] { read_image(tmp / "img.bmp"); }), "img.bmp", "unknown image file extension");
  write_image(tmp / "ok.png", img);
  check(error_of([&] { read_image(tmp / "ok.png"); }), "ok.png", "not supported");
  check(error_of([&] { write_image(tmp / "w.exr", img, PngWindow{0, 1, false}); }), "w.exr", ".png");
  check(error_of([&] { write_image(tmp / "w.png", img, PngWindow{1, 1, false}); }), "w.png", "window");
  check(error_of([&] { write_image(tmp / "d.png", img, PngWindow{0, 1, false, 12}); }), "d.png", "bit depth");
  check(error_of([&] { write_image(tmp / "empty.exr", Image()); }), "empty.exr", "empty");
  Image broken(4, 3);
  broken.pixels.resize(5);
  check(error_of([&] { write_image(tmp / "broken.pfm", broken); }), "broken.pfm", "pixels");
  for (const char* name : {"a.exr", "a.pfm", "a.png"})
    check(error_of([&] { write_image(tmp / "no_such_dir" + std::string("/") + name, img); }), name, "");

  check(error_of([&] { read_image(tmp / "missing.exr"); }), "missing.exr", "no such file");
  write_file(tmp / "junk.exr", text("this is not an EXR file at all"));
  check(error_of([&] { read_image(tmp / "junk.exr"); }), "junk.exr", "EXR");
  const Image big = awkward_image(64, 64);
  write_image(tmp / "full.exr", big);
  Bytes exr = read_file(tmp / "full.exr");
  exr.resize(exr.size() / 2);
  write_file(tmp / "cut.exr", exr);
  check(error_of([&] { read_image(tmp / "cut.exr"); }), "cut.exr", "EXR");
}
