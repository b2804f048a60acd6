#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <unistd.h>
#include <zlib.h>

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>

#include <cmath>
#include <cstdint>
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

std::uint32_t be32(const unsigned char* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

// A minimal PNG decoder for what write_image produces: checks the
// signature, every chunk CRC, IHDR, inflates the IDAT data and removes
// the filter bytes (which must be 0). Returns the 16-bit samples.
struct DecodedPng {
  std::uint32_t width = 0, height = 0;
  int bit_depth = 0, colour_type = -1, compression = -1, filter = -1, interlace = -1;
  std::vector<std::string> chunk_types;
  std::vector<std::uint16_t> samples;
  std::uint16_t at(std::uint32_t c, std::uint32_t r) const { return samples[r * width + c]; }
};

DecodedPng decode_png(const Bytes& file) {
  const unsigned char signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  REQUIRE(file.size() > 8);
  REQUIRE(std::memcmp(file.data(), signature, 8) == 0);
  DecodedPng png;
  Bytes idat;
  std::size_t pos = 8;
  while (pos < file.size()) {
    REQUIRE(pos + 12 <= file.size());
    const std::uint32_t length = be32(&file[pos]);
    REQUIRE(pos + 12 + length <= file.size());
    const std::string type(reinterpret_cast<const char*>(&file[pos + 4]), 4);
    const unsigned char* data = &file[pos + 8];
    const std::uint32_t crc = static_cast<std::uint32_t>(crc32(crc32(0, Z_NULL, 0), &file[pos + 4], 4 + length));
    INFO("chunk " << type);
    CHECK(be32(data + length) == crc);
    png.chunk_types.push_back(type);
    if (type == "IHDR") {
      REQUIRE(length == 13);
      png.width = be32(data);
      png.height = be32(data + 4);
      png.bit_depth = data[8];
      png.colour_type = data[9];
      png.compression = data[10];
      png.filter = data[11];
      png.interlace = data[12];
    } else if (type == "IDAT") {
      idat.insert(idat.end(), data, data + length);
    }
    pos += 12 + length;
  }
  REQUIRE(pos == file.size());
  const std::size_t row_bytes = 1 + 2 * std::size_t{png.width};
  Bytes raw(row_bytes * png.height);
  uLongf raw_size = raw.size();
  REQUIRE(uncompress(raw.data(), &raw_size, idat.data(), idat.size()) == Z_OK);
  REQUIRE(raw_size == raw.size());
  for (std::uint32_t r = 0; r < png.height; ++r) {
    REQUIRE(raw[r * row_bytes] == 0);  // filter type None
    for (std::uint32_t c = 0; c < png.width; ++c) {
      const unsigned char* s = &raw[r * row_bytes + 1 + 2 * c];
      png.samples.push_back(static_cast<std::uint16_t>((s[0] << 8) | s[1]));
    }
  }
  return png;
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

TEST_CASE("PNG: 16-bit grey, CRCs, window, clamping and inversion", "[image_io]") {
  TempDir tmp("fwvr_image_io", "png");
  Image img(5, 3);
  // Window [10, 20]: below -> 0, lo -> 0, middle -> 32768 (32767.5 rounds up),
  // hi -> 65535, above -> 65535, NaN -> 0.
  img.pixels = {5.f, 10.f, 15.f, 20.f, 30.f,
                12.5f, 17.5f, std::nanf(""), 10.f, 20.f,
                11.f, 11.f, 11.f, 11.f, 11.f};
  const std::string path = tmp / "img.png";
  write_image(path, img, PngWindow{10.f, 20.f, false});
  DecodedPng png = decode_png(read_file(path));
  CHECK(png.chunk_types == std::vector<std::string>{"IHDR", "IDAT", "IEND"});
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
  png = decode_png(read_file(tmp / "inv.png"));
  CHECK(png.at(1, 0) == 65535);
  CHECK(png.at(3, 0) == 0);
  CHECK(png.at(2, 1) == 65535);  // NaN shows white when inverted
  CHECK(png.at(0, 1) == 65535 - 16384);

  // Auto window: min -> 0, max -> 65535 over the finite pixels.
  Image ramp(64, 40);
  for (std::size_t i = 0; i < ramp.pixels.size(); ++i) ramp.pixels[i] = -3.f + 0.01f * static_cast<float>(i);
  ramp.pixels[7] = std::numeric_limits<float>::infinity();  // ignored by the window, clamped to white
  write_image(tmp / "auto.png", ramp);
  png = decode_png(read_file(tmp / "auto.png"));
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
  png = decode_png(read_file(tmp / "flat.png"));
  for (std::uint16_t s : png.samples) CHECK(s == 0);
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
