#include "common/image_io.h"

#include <png.h>

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <vector>

#include "common/error.h"

namespace fwvr {
namespace {

namespace fs = std::filesystem;

enum class ImageFormat { kExr, kPfm, kPng };

ImageFormat format_of(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".exr") return ImageFormat::kExr;
  if (ext == ".pfm") return ImageFormat::kPfm;
  if (ext == ".png") return ImageFormat::kPng;
  throw Error(path + ": unknown image file extension (expected .exr, .pfm or .png)");
}

void check_image(const std::string& path, const Image& image) {
  require(image.width > 0 && image.height > 0,
          path + ": cannot write an empty image (" + std::to_string(image.width) + "x" +
              std::to_string(image.height) + ")");
  require(image.pixels.size() == static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height),
          path + ": image has " + std::to_string(image.pixels.size()) + " pixels for " +
              std::to_string(image.width) + "x" + std::to_string(image.height));
}

void write_bytes(const std::string& path, const std::vector<unsigned char>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  require(out.is_open(), path + ": cannot open for writing");
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  out.close();
  require(!out.fail(), path + ": write failed");
}

std::vector<unsigned char> read_bytes(const std::string& path) {
  std::error_code ec;
  require(fs::is_regular_file(path, ec), path + ": no such file");
  std::ifstream in(path, std::ios::binary);
  require(in.is_open(), path + ": cannot open");
  const std::uint64_t size = fs::file_size(path, ec);
  require(!ec, path + ": cannot get file size");
  std::vector<unsigned char> bytes(size);
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size));
  require(static_cast<std::uint64_t>(in.gcount()) == size, path + ": read failed");
  return bytes;
}

// ---- EXR --------------------------------------------------------------------

void write_exr(const std::string& path, const Image& image) {
  try {
    Imf::Header header(image.width, image.height);
    header.compression() = Imf::ZIP_COMPRESSION;
    header.channels().insert("Y", Imf::Channel(Imf::FLOAT));
    Imf::OutputFile file(path.c_str(), header);
    Imf::FrameBuffer frame;
    // Slice strides in bytes: x = one float, y = one row. OpenEXR does not
    // write through the pointer; the const_cast is its API.
    frame.insert("Y", Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(const_cast<float*>(image.pixels.data())),
                                 sizeof(float), sizeof(float) * static_cast<std::size_t>(image.width)));
    file.setFrameBuffer(frame);
    file.writePixels(image.height);
  } catch (const std::exception& e) {  // Iex::BaseExc derives from std::exception
    throw Error(path + ": cannot write EXR: " + e.what());
  }
}

Image read_exr(const std::string& path) {
  std::error_code ec;
  require(fs::is_regular_file(path, ec), path + ": no such file");
  try {
    Imf::InputFile file(path.c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    const long long w = static_cast<long long>(dw.max.x) - dw.min.x + 1;
    const long long h = static_cast<long long>(dw.max.y) - dw.min.y + 1;
    require(w >= 1 && h >= 1 && w <= kMaxImageSide && h <= kMaxImageSide && w * h <= kMaxImagePixels,
            path + ": absurd EXR size " + std::to_string(w) + "x" + std::to_string(h));
    const Imf::ChannelList& channels = file.header().channels();
    int count = 0;
    for (auto it = channels.begin(); it != channels.end(); ++it) ++count;
    const bool has_y = channels.findChannel("Y") != nullptr;
    require(has_y || count == 1, path + ": EXR has " + std::to_string(count) + " channels and none is named Y");
    const std::string name(has_y ? "Y" : channels.begin().name());
    Image image(static_cast<int>(w), static_cast<int>(h));
    Imf::FrameBuffer frame;
    // The slice base is shifted so that pixel (dw.min.x, dw.min.y) lands at
    // pixels[0]; OpenEXR's documented idiom for data windows not at 0.
    char* base = reinterpret_cast<char*>(image.pixels.data()) -
                 (static_cast<std::ptrdiff_t>(dw.min.x) + static_cast<std::ptrdiff_t>(dw.min.y) * w) *
                     static_cast<std::ptrdiff_t>(sizeof(float));
    frame.insert(name, Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * static_cast<std::size_t>(w)));
    file.setFrameBuffer(frame);
    file.readPixels(dw.min.y, dw.max.y);
    return image;
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(path + ": cannot read EXR: " + e.what());
  }
}

// ---- PFM --------------------------------------------------------------------
// Hand-written on purpose: a three-token text header and raw float rows; none
// of our libraries (OpenEXR, libpng, ITK) reads or writes PFM.

void write_pfm(const std::string& path, const Image& image) {
  const std::string header = "Pf\n" + std::to_string(image.width) + " " + std::to_string(image.height) + "\n-1\n";
  const std::size_t row_bytes = sizeof(float) * static_cast<std::size_t>(image.width);
  std::vector<unsigned char> bytes(header.begin(), header.end());
  bytes.resize(header.size() + row_bytes * static_cast<std::size_t>(image.height));
  unsigned char* out = bytes.data() + header.size();
  for (int r = image.height - 1; r >= 0; --r, out += row_bytes) {  // bottom row first
    std::memcpy(out, &image.pixels[static_cast<std::size_t>(r) * image.width], row_bytes);
    if constexpr (std::endian::native == std::endian::big)
      for (std::size_t i = 0; i < row_bytes; i += 4) std::reverse(out + i, out + i + 4);
  }
  write_bytes(path, bytes);
}

Image read_pfm(const std::string& path) {
  const std::vector<unsigned char> bytes = read_bytes(path);
  // Header: "Pf", whitespace, width, whitespace, height, whitespace, scale,
  // then exactly one whitespace byte before the data (usually '\n').
  std::size_t pos = 0;
  auto skip_space = [&] {
    while (pos < bytes.size() && std::isspace(bytes[pos])) ++pos;
  };
  auto token = [&](std::size_t max_len) {
    skip_space();
    std::string t;
    while (pos < bytes.size() && !std::isspace(bytes[pos]) && t.size() <= max_len) t += static_cast<char>(bytes[pos++]);
    return t;
  };
  require(bytes.size() >= 2 && bytes[0] == 'P' && (bytes[1] == 'f' || bytes[1] == 'F'),
          path + ": not a PFM file (no \"Pf\" signature)");
  require(bytes[1] == 'f', path + ": colour PFM (\"PF\") not supported, expected greyscale \"Pf\"");
  pos = 2;
  require(pos < bytes.size() && std::isspace(bytes[pos]), path + ": bad PFM header after the signature");
  auto parse_int = [&](const std::string& t, const char* what) {
    require(!t.empty() && t.size() <= 9 && std::all_of(t.begin(), t.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }),
            path + ": bad PFM " + what + " \"" + t + "\"");
    return std::stoll(t);
  };
  const long long w = parse_int(token(16), "width");
  const long long h = parse_int(token(16), "height");
  const std::string scale_text = token(32);
  double scale = 0;
  std::size_t used = 0;
  try {
    scale = std::stod(scale_text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  require(used > 0 && used == scale_text.size() && std::isfinite(scale) && scale != 0,
          path + ": bad PFM scale \"" + scale_text + "\"");
  require(pos < bytes.size() && std::isspace(bytes[pos]), path + ": PFM header not terminated");
  ++pos;
  require(w >= 1 && h >= 1 && w <= kMaxImageSide && h <= kMaxImageSide && w * h <= kMaxImagePixels,
          path + ": absurd PFM size " + std::to_string(w) + "x" + std::to_string(h));
  const std::uint64_t data_bytes = static_cast<std::uint64_t>(w) * static_cast<std::uint64_t>(h) * 4;
  const std::uint64_t have = bytes.size() - pos;
  require(have >= data_bytes, path + ": truncated PFM: " + std::to_string(have) + " data bytes, expected " +
                                  std::to_string(data_bytes));
  require(have == data_bytes, path + ": PFM has " + std::to_string(have - data_bytes) + " bytes after the data");

  const bool file_little = scale < 0;
  const bool swap = file_little != (std::endian::native == std::endian::little);
  Image image(static_cast<int>(w), static_cast<int>(h));
  const unsigned char* in = bytes.data() + pos;
  for (long long r = h - 1; r >= 0; --r) {  // bottom row first
    for (long long c = 0; c < w; ++c, in += 4) {
      unsigned char b[4] = {in[0], in[1], in[2], in[3]};
      if (swap) std::reverse(b, b + 4);
      std::memcpy(&image.pixels[static_cast<std::size_t>(r * w + c)], b, 4);
    }
  }
  return image;
}

// ---- PNG --------------------------------------------------------------------

// libpng reports an error by calling its error function, which must not
// return; ours records the message and longjmps back into encode_png. No
// object with a destructor lives in encode_png between setjmp and the jump
// (the rows, the file and the message buffer belong to the caller).
struct PngErrorState {
  char message[256] = {};
};

void on_png_error(png_structp png, png_const_charp message) {
  auto* state = static_cast<PngErrorState*>(png_get_error_ptr(png));
  std::snprintf(state->message, sizeof state->message, "%s", message);
  png_longjmp(png, 1);
}

void on_png_warning(png_structp, png_const_charp) {}  // nothing we write can warn

// Writes grey rows of `bits` (8 or 16, samples big-endian) to `file`.
// Returns false with state.message set on a libpng error.
bool encode_png(std::FILE* file, std::uint32_t width, std::uint32_t height, int bits,
                unsigned char* const* rows, PngErrorState& state) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, on_png_error, on_png_warning);
  if (!png) {
    std::snprintf(state.message, sizeof state.message, "png_create_write_struct failed");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (!info || setjmp(png_jmpbuf(png))) {
    if (!info) std::snprintf(state.message, sizeof state.message, "png_create_info_struct failed");
    png_destroy_write_struct(&png, info ? &info : nullptr);
    return false;
  }
  png_init_io(png, file);
  png_set_IHDR(png, info, width, height, bits, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_write_image(png, const_cast<png_bytepp>(rows));  // libpng does not write through them
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

void write_png(const std::string& path, const Image& image, const PngWindow& window) {
  require(std::isfinite(window.lo) && std::isfinite(window.hi) && window.lo < window.hi,
          path + ": bad PNG window [" + std::to_string(window.lo) + ", " + std::to_string(window.hi) + "]");
  require(window.bits == 8 || window.bits == 16,
          path + ": PNG bit depth must be 8 or 16, got " + std::to_string(window.bits));
  const std::size_t w = static_cast<std::size_t>(image.width), h = static_cast<std::size_t>(image.height);
  const std::size_t bytes_per_sample = window.bits / 8;
  const double max_sample = window.bits == 16 ? 65535.0 : 255.0;
  std::vector<unsigned char> raw(bytes_per_sample * w * h);
  std::vector<unsigned char*> rows(h);
  const double scale = 1.0 / (static_cast<double>(window.hi) - window.lo);
  for (std::size_t r = 0; r < h; ++r) {
    unsigned char* row = rows[r] = raw.data() + r * bytes_per_sample * w;
    for (std::size_t c = 0; c < w; ++c) {
      const float x = image.pixels[r * w + c];
      double t = std::isnan(x) ? 0.0 : std::clamp((x - static_cast<double>(window.lo)) * scale, 0.0, 1.0);
      if (window.invert) t = 1.0 - t;
      const auto v = static_cast<std::uint16_t>(std::lround(t * max_sample));
      if (bytes_per_sample == 2) {  // PNG samples are big-endian
        row[2 * c] = static_cast<unsigned char>(v >> 8);
        row[2 * c + 1] = static_cast<unsigned char>(v & 0xff);
      } else {
        row[c] = static_cast<unsigned char>(v);
      }
    }
  }
  const std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(std::fopen(path.c_str(), "wb"), std::fclose);
  require(file != nullptr, path + ": cannot open for writing");
  PngErrorState state;
  require(encode_png(file.get(), static_cast<std::uint32_t>(w), static_cast<std::uint32_t>(h), window.bits,
                     rows.data(), state),
          path + ": cannot write PNG: " + state.message);
  require(std::fflush(file.get()) == 0 && !std::ferror(file.get()), path + ": write failed");
}

}  // namespace

PngWindow auto_window(const Image& image, bool invert) {
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  for (float x : image.pixels)
    if (std::isfinite(x)) {
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
  if (!(lo <= hi)) return {0.f, 1.f, invert};
  if (lo == hi) return {lo, lo + std::max(1.f, std::abs(lo) * 1e-6f), invert};
  return {lo, hi, invert};
}

void write_image(const std::string& path, const Image& image) {
  const ImageFormat format = format_of(path);
  check_image(path, image);
  switch (format) {
    case ImageFormat::kExr: write_exr(path, image); break;
    case ImageFormat::kPfm: write_pfm(path, image); break;
    case ImageFormat::kPng: write_png(path, image, auto_window(image)); break;
  }
}

void write_image(const std::string& path, const Image& image, const PngWindow& window) {
  require(format_of(path) == ImageFormat::kPng, path + ": a grey window applies only to .png files");
  check_image(path, image);
  write_png(path, image, window);
}

Image read_image(const std::string& path) {
  switch (format_of(path)) {
    case ImageFormat::kExr: return read_exr(path);
    case ImageFormat::kPfm: return read_pfm(path);
    case ImageFormat::kPng: break;
  }
  throw Error(path + ": reading PNG is not supported (PNG is a viewing format; use .exr or .pfm)");
}

}  // namespace fwvr
