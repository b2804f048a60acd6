#include "server/volume_io.h"

#include <algorithm>
#include <bit>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <vector>

#include <zlib.h>

#include <itkGDCMImageIO.h>
#include <itkGDCMSeriesFileNames.h>
#include <itkImage.h>
#include <itkImageIOBase.h>
#include <itkImageSeriesReader.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>

#include "common/error.h"

namespace fwvr {
namespace {

namespace fs = std::filesystem;

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string base_name(const std::string& path) { return fs::path(path).filename().string(); }

void require_regular_file(const std::string& path) {
  std::error_code ec;
  const auto status = fs::status(path, ec);
  require(!ec && fs::exists(status), path + ": no such file");
  require(fs::is_regular_file(status), path + ": not a regular file");
}

// Checks sizes before anything is allocated.
void check_dims(const std::string& path, const std::array<std::uint64_t, 3>& n) {
  for (int a = 0; a < 3; ++a)
    require(n[a] >= 1 && n[a] <= static_cast<std::uint64_t>(kMaxVolumeDim),
            path + ": absurd dims " + std::to_string(n[0]) + "x" + std::to_string(n[1]) + "x" +
                std::to_string(n[2]) + " (each size must be in [1, " +
                std::to_string(kMaxVolumeDim) + "])");
  const std::uint64_t total = n[0] * n[1] * n[2];  // <= 4096^3, no overflow
  require(total <= kMaxVolumeVoxels,
          path + ": absurd dims " + std::to_string(n[0]) + "x" + std::to_string(n[1]) + "x" +
              std::to_string(n[2]) + " (" + std::to_string(total) + " voxels, limit " +
              std::to_string(kMaxVolumeVoxels) + ")");
}

void check_spacing(const std::string& path, const std::array<double, 3>& s) {
  for (int a = 0; a < 3; ++a)
    require(std::isfinite(s[a]) && s[a] > 0,
            path + ": bad spacing " + std::to_string(s[a]) + " along axis " + "xyz"[a] +
                " (must be finite and > 0)");
}

// Converts `count` voxels of type T (native byte order) to float.
template <typename T>
void to_float(const unsigned char* bytes, std::size_t count, float* out) {
  for (std::size_t i = 0; i < count; ++i) {
    T v;
    std::memcpy(&v, bytes + i * sizeof(T), sizeof(T));
    out[i] = static_cast<float>(v);
  }
}

// Byte-swaps `count` items of `width` bytes in place.
void swap_bytes(unsigned char* bytes, std::size_t count, std::size_t width) {
  for (std::size_t i = 0; i < count; ++i) std::reverse(bytes + i * width, bytes + (i + 1) * width);
}

enum class VoxelType { kUint8, kInt16, kUint16, kInt32, kFloat32, kFloat64 };

VoxelType voxel_type_of(const std::string& canonical) {
  if (canonical == "uint8") return VoxelType::kUint8;
  if (canonical == "int16") return VoxelType::kInt16;
  if (canonical == "uint16") return VoxelType::kUint16;
  if (canonical == "int32") return VoxelType::kInt32;
  if (canonical == "float64") return VoxelType::kFloat64;
  return VoxelType::kFloat32;
}

void convert(VoxelType type, const unsigned char* bytes, std::size_t count, float* out) {
  switch (type) {
    case VoxelType::kUint8: to_float<std::uint8_t>(bytes, count, out); break;
    case VoxelType::kInt16: to_float<std::int16_t>(bytes, count, out); break;
    case VoxelType::kUint16: to_float<std::uint16_t>(bytes, count, out); break;
    case VoxelType::kInt32: to_float<std::int32_t>(bytes, count, out); break;
    case VoxelType::kFloat32: to_float<float>(bytes, count, out); break;
    case VoxelType::kFloat64: to_float<double>(bytes, count, out); break;
  }
}

enum class Format { kNrrd, kNifti, kMeta };

const char* format_name(Format f) {
  switch (f) {
    case Format::kNrrd: return "NRRD";
    case Format::kNifti: return "NIfTI-1";
    case Format::kMeta: return "MetaImage";
  }
  return "";
}

// The ITK reader for a file name, chosen by extension.
std::pair<Format, itk::ImageIOBase::Pointer> make_image_io(const std::string& path) {
  const std::string name = lower(base_name(path));
  if (ends_with(name, ".nrrd") || ends_with(name, ".nhdr"))
    return {Format::kNrrd, itk::NrrdImageIO::New().GetPointer()};
  if (ends_with(name, ".nii") || ends_with(name, ".nii.gz"))
    return {Format::kNifti, itk::NiftiImageIO::New().GetPointer()};
  if (ends_with(name, ".mha") || ends_with(name, ".mhd"))
    return {Format::kMeta, itk::MetaImageIO::New().GetPointer()};
  throw Error(path + ": unknown volume file extension (expected .nrrd, .nhdr, .nii, .nii.gz, .mha "
              "or .mhd; headerless raw data needs read_raw_volume with explicit dims and type)");
}

std::uint64_t file_size_or_throw(const std::string& path, const std::string& what) {
  std::error_code ec;
  const std::uint64_t size = fs::file_size(what, ec);
  require(!ec, path + ": cannot get the size of " + what + ": " + ec.message());
  return size;
}

// The raw NIfTI-1 header (348 bytes; .nii.gz decompressed) and whether its
// byte order is the other one. niftilib (nifti1_io.c need_nhdr_swap) decides
// the order by dim[0], which must be 1..7, and only when dim[0] is 0 by
// sizeof_hdr; we decide as it does, then require sizeof_hdr = 348 in that
// order, so every field we check below is the value ITK will use. (Deciding
// by sizeof_hdr alone read a header with a foreign sizeof_hdr swapped, and
// its NaN srow as finite: found by tests/fuzz volume_nifti, input kept as
// tests/fuzz/corpus/volume_nifti/sizeof_hdr_order_abort.)
struct NiftiHeader {
  unsigned char bytes[348];
  bool swap = false;
  template <class T>
  T field(std::size_t offset) const {
    T value;
    std::memcpy(&value, bytes + offset, sizeof value);
    if (swap) {
      unsigned char* p = reinterpret_cast<unsigned char*>(&value);
      std::reverse(p, p + sizeof value);
    }
    return value;
  }
};

// Sets h.swap from dim[0] (offset 40) and checks sizeof_hdr (offset 0).
void decide_nifti_byte_order(const std::string& path, NiftiHeader& h) {
  h.swap = false;
  const std::int16_t dim0 = h.field<std::int16_t>(40);
  h.swap = true;
  const std::int16_t dim0_swapped = h.field<std::int16_t>(40);
  h.swap = !(dim0 >= 1 && dim0 <= 7);
  require((dim0 >= 1 && dim0 <= 7) || (dim0_swapped >= 1 && dim0_swapped <= 7),
          path + ": not a NIfTI-1 header: dim[0] is " + std::to_string(dim0) + " (must be 1..7)");
  const std::int32_t sizeof_hdr = h.field<std::int32_t>(0);
  require(sizeof_hdr == 348, path + ": not a NIfTI-1 header: sizeof_hdr is " + std::to_string(sizeof_hdr) +
                                 " in the byte order dim[0] gives (must be 348)");
}

NiftiHeader read_nifti_header(const std::string& path) {
  gzFile gz = gzopen(path.c_str(), "rb");  // reads uncompressed files transparently
  require(gz != nullptr, path + ": cannot open");
  NiftiHeader h;
  const int got = gzread(gz, h.bytes, sizeof h.bytes);
  gzclose(gz);
  require(got == static_cast<int>(sizeof h.bytes), path + ": NIfTI header shorter than 348 bytes");
  decide_nifti_byte_order(path, h);
  return h;
}

// Before ITK reads the header: ITK 5.2 builds the orientation from the
// quaternion and srow fields through vnl_svd, which calls abort() on a
// non-finite element and, on elements of 1e35..1e38, did not return within
// 20 s (both found by tests/fuzz volume_nifti), so one hostile file would end
// or hang the server. Every one of these fields is refused beyond
// kMaxNiftiGeometry in magnitude: they are millimetres (offsets, spacings),
// quaternion components (|b|, |c|, |d| <= 1), qfac (+-1) or times, and no
// scanner's geometry comes near 1e9 mm (1000 km); the 3x3 products the SVD
// forms stay far inside float range. nifti1.h offsets: pixdim[8] 76,
// quatern_b..qoffset_z 256..276, srow_x/y/z 280..324 (all float).
constexpr float kMaxNiftiGeometry = 1e9f;

void check_nifti_orientation_fields(const std::string& path) {
  const NiftiHeader h = read_nifti_header(path);
  auto finite_run = [&](std::size_t offset, int count, const char* name) {
    for (int i = 0; i < count; ++i) {
      const float v = h.field<float>(offset + 4 * static_cast<std::size_t>(i));
      const std::string field = path + ": NIfTI " + name + "[" + std::to_string(i) + "] (" + std::to_string(v) + ")";
      require(std::isfinite(v), path + ": non-finite NIfTI " + name + "[" + std::to_string(i) + "] (" +
                                    std::to_string(v) + ")");
      require(std::fabs(v) <= kMaxNiftiGeometry, field + " is beyond 1e9 in magnitude");
    }
  };
  finite_run(76, 8, "pixdim");
  finite_run(256, 6, "quatern_b..qoffset_z");
  finite_run(280, 12, "srow_x..srow_z");
}

// Two NIfTI quirks ITK does not report, so we read the raw header and count
// the payload ourselves:
// * niftilib zero-fills whatever a file lacks and ITK raises no error, so a
//   truncated .nii or .nii.gz would load with a black tail. The payload must
//   be vox_offset + voxels * bitpix / 8 bytes; for .nii.gz that means
//   decompressing once more just to count (zlib's gzread also checks the
//   gzip CRC and length trailer, so a cut or corrupt stream is caught).
// * niftilib replaces a zero or non-finite pixdim by 1 before ITK sees it;
//   we refuse it like any other bad spacing (see the header).
void check_nifti_file(const std::string& path, unsigned spatial_dims, std::uint64_t voxels) {
  gzFile gz = gzopen(path.c_str(), "rb");  // reads uncompressed files transparently
  require(gz != nullptr, path + ": cannot open");
  gzbuffer(gz, 1 << 17);
  NiftiHeader h;
  const int got_header = gzread(gz, h.bytes, sizeof h.bytes);
  if (got_header != static_cast<int>(sizeof h.bytes)) {
    gzclose(gz);
    throw Error(path + ": NIfTI header shorter than 348 bytes");
  }
  try {
    decide_nifti_byte_order(path, h);
  } catch (const Error&) {
    gzclose(gz);
    throw;
  }
  // nifti1.h offsets: bitpix 72 (int16), pixdim[8] 76 (float), vox_offset 108 (float).
  const int bitpix = h.field<std::int16_t>(72);
  const float vox_offset = h.field<float>(108);
  for (unsigned a = 0; a < spatial_dims; ++a) {
    const float pixdim = h.field<float>(76 + 4 * (a + 1));
    if (!(std::isfinite(pixdim) && pixdim != 0.f)) {
      gzclose(gz);
      throw Error(path + ": bad spacing pixdim[" + std::to_string(a + 1) + "] = " + std::to_string(pixdim) +
                  " (must be finite and non-zero)");
    }
  }
  if (!(vox_offset >= 348.f && vox_offset < 1e9f && bitpix > 0 && bitpix % 8 == 0 && bitpix <= 128)) {
    gzclose(gz);
    throw Error(path + ": bad NIfTI vox_offset " + std::to_string(vox_offset) + " or bitpix " +
                std::to_string(bitpix));
  }
  const std::uint64_t needed =
      static_cast<std::uint64_t>(vox_offset) + voxels * static_cast<std::uint64_t>(bitpix / 8);

  std::uint64_t total = 0;
  int got = 0;
  if (gzdirect(gz)) {
    gzclose(gz);
    total = file_size_or_throw(path, path);
  } else {
    total = sizeof h.bytes;
    std::vector<char> chunk(1 << 18);
    while ((got = gzread(gz, chunk.data(), static_cast<unsigned>(chunk.size()))) > 0)
      total += static_cast<unsigned>(got);
    int status = Z_OK;
    const std::string zlib_message = got < 0 ? gzerror(gz, &status) : "";
    gzclose(gz);
    require(got == 0, path + ": corrupt or cut gzip stream after " + std::to_string(total) +
                          " bytes (zlib: " + zlib_message + ")");
  }
  require(total >= needed, path + ": truncated voxel data: " + std::to_string(total) +
                               " bytes (after decompression), the header needs " + std::to_string(needed));
}

// Inflates `size` bytes (or to the end when size < 0) of `file` from
// `offset`, returning the number of bytes produced; zlib or gzip headers.
std::uint64_t inflated_size(const std::string& path, const std::string& file, std::uint64_t offset,
                            long long size) {
  std::ifstream in(file, std::ios::binary);
  require(in.good(), path + ": cannot open " + file);
  in.seekg(static_cast<std::streamoff>(offset));
  z_stream zs{};
  require(inflateInit2(&zs, 15 + 32) == Z_OK, path + ": zlib inflateInit failed");
  std::vector<unsigned char> input(1 << 16), output(1 << 18);
  std::uint64_t produced = 0;
  long long left = size;
  int rc = Z_OK;
  while (rc != Z_STREAM_END) {
    if (zs.avail_in == 0) {
      std::streamsize want = static_cast<std::streamsize>(input.size());
      if (left >= 0) want = std::min<std::streamsize>(want, left);
      in.read(reinterpret_cast<char*>(input.data()), want);
      const std::streamsize n = in.gcount();
      if (n == 0) break;  // input ended before the stream did
      if (left >= 0) left -= n;
      zs.next_in = input.data();
      zs.avail_in = static_cast<uInt>(n);
    }
    zs.next_out = output.data();
    zs.avail_out = static_cast<uInt>(output.size());
    rc = inflate(&zs, Z_NO_FLUSH);
    produced += output.size() - zs.avail_out;
    if (rc != Z_OK && rc != Z_STREAM_END && rc != Z_BUF_ERROR) break;
  }
  inflateEnd(&zs);
  require(rc == Z_STREAM_END, path + ": corrupt or cut zlib data in " + file + " after " +
                                  std::to_string(produced) + " bytes");
  return produced;
}

// ElementDataFile as MetaIO parsed it, refused when it is a file list
// ("LIST ...") or a file name pattern (a '%' in it), MetaIO's own tests for
// those, before MetaIO reads any data: its pattern reader uses the name as
// the printf format of each slice's file name (string_format<int>) and steps
// from min to max by a step taken from the file, which made it divide by
// zero (SIGFPE) or throw a std::length_error that ended in std::terminate,
// and its list reader takes file names and a slice dimension from the
// header unchecked; found by tests/fuzz volume_mha, inputs kept in
// tests/fuzz/corpus/volume_mha/pattern_*. A volume here is one data block,
// LOCAL or in one file.
// Before MetaIO parses the header: NDims must be 1..8 wherever MetaIO may
// read it. MetaIO reads DimSize, ElementSpacing, Offset and the other
// per-axis arrays with NDims values each; "NDims = 3666...6" (a huge value)
// kept ReadImageInformation reading a failed stream for more than 35 s (a
// hang; tests/fuzz volume_mha, input kept as
// tests/fuzz/corpus/volume_mha/ndims_huge_hang). MetaIO's key parser ends a
// key at a NUL byte, takes '=' or ':' as the separator and looks for it
// across line ends, so rather than parse as it does we check every
// occurrence of "NDims" (any case) in the whole file: the number after the
// next '=' or ':', as strtod reads it, must be an integer in 1..8 (a file
// whose voxel data happens to hold such bytes is refused: a clear error).
void check_meta_ndims(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  require(in.good(), path + ": cannot open");
  constexpr std::size_t kChunk = 1 << 20, kKeep = 4096;  // kKeep: a key and its value across a chunk boundary
  std::string window;
  std::vector<char> chunk(kChunk);
  std::uint64_t window_start = 0;
  bool at_end = false;
  while (!at_end) {
    in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    const std::size_t got = static_cast<std::size_t>(in.gcount());
    at_end = got < chunk.size();
    window.append(chunk.data(), got);
    const std::string low = lower(window);
    // Keys that start in the last kKeep bytes wait for the next chunk.
    const std::size_t limit = at_end ? low.size() : low.size() - std::min(low.size(), kKeep);
    for (std::size_t k = low.find("ndims"); k != std::string::npos && k < limit; k = low.find("ndims", k + 1)) {
      // Past the window means more than kKeep bytes on: refused, not skipped.
      const std::string far = path + ": MetaImage NDims at byte " + std::to_string(window_start + k) +
                              " without a number within " + std::to_string(kKeep) + " bytes";
      const std::size_t sep = low.find_first_of("=:", k + 5);
      if (sep == std::string::npos) {
        require(at_end, far);
        continue;  // no value: MetaIO fails on its own
      }
      std::size_t v = sep + 1;
      while (v < window.size() && std::isspace(static_cast<unsigned char>(window[v]))) ++v;
      if (v == window.size()) {
        require(at_end, far);
        continue;
      }
      const std::string rest = window.substr(v, 64);
      char* end = nullptr;
      const double n = std::strtod(rest.c_str(), &end);
      if (end == rest.c_str()) continue;  // not a number: MetaIO fails on its own
      require(n >= 1 && n <= 8 && n == std::floor(n),
              path + ": MetaImage NDims " + rest.substr(0, static_cast<std::size_t>(std::min<std::ptrdiff_t>(end - rest.c_str(), 24))) +
                  " at byte " + std::to_string(window_start + k) + " (must be 1..8)");
    }
    window_start += limit;
    window.erase(0, limit);
  }
}

struct MetaHeader {
  std::string data_file;   // ElementDataFile
  bool compressed = false;  // CompressedData
  int header_size = 0;      // HeaderSize
};

MetaHeader metaio_header(const std::string& path, itk::ImageIOBase& io) {
  auto* meta = dynamic_cast<itk::MetaImageIO*>(&io);
  require(meta != nullptr && meta->GetMetaImagePointer() != nullptr, path + ": no MetaImage header");
  const MetaImage& m = *meta->GetMetaImagePointer();
  MetaHeader h{m.ElementDataFileName(), m.CompressedData(), m.HeaderSize()};
  require(h.data_file.compare(0, 4, "LIST") != 0 && h.data_file.find('%') == std::string::npos,
          path + ": MetaImage ElementDataFile \"" + h.data_file.substr(0, 64) +
              "\" is a file list or pattern; only LOCAL or one data file is supported");
  return h;
}

// MetaIO prints "M_ReadElementsData: data not read completely" to stderr
// for a short uncompressed data block and ITK then returns the partly filled
// buffer without an error. We read the header ourselves to find where the
// data lies: ElementDataFile is by definition the last key; LOCAL data
// starts right after its line, an external file is named relative to the
// header (HeaderSize bytes skipped, -1 = data at the end of the file).
// MetaIO also only prints "Uncompress failed" for a cut or corrupt
// compressed block, so compressed data is inflated once to check it.
// `metaio` is the header as MetaIO itself parsed it (after ITK's
// ReadImageInformation); our reading must find the same ElementDataFile,
// CompressedData and HeaderSize, or the file is refused (MetaIO's parser
// also splits keys at ':' and ends them at a NUL byte, so a header can mean
// one thing to it and another to a line parser). An empty ElementDataFile
// is refused: MetaIO then took the compressed block's size from a failed
// stream and asked new[] for 2^63 bytes (tests/fuzz volume_mha, input kept
// as tests/fuzz/corpus/volume_mha/empty_data_file_alloc).
void check_meta_payload(const std::string& path, std::uint64_t data_bytes, const MetaHeader& metaio) {
  std::ifstream in(path, std::ios::binary);
  require(in.good(), path + ": cannot open");
  std::string line, data_file;
  bool compressed = false;
  long long header_size = 0, compressed_size = -1;
  std::uint64_t data_offset = 0;
  constexpr std::streamoff kMaxHeader = 1 << 20;
  while (std::getline(in, line) && in.tellg() < kMaxHeader) {
    const std::size_t eq = line.find('=');
    if (eq == std::string::npos) continue;
    auto trim = [](std::string t) {
      const char* ws = " \t\r";
      const std::size_t b = t.find_first_not_of(ws);
      if (b == std::string::npos) return std::string();
      return t.substr(b, t.find_last_not_of(ws) - b + 1);
    };
    const std::string key = trim(line.substr(0, eq)), value = trim(line.substr(eq + 1));
    if (key == "CompressedData") compressed = lower(value) == "true";
    if (key == "HeaderSize") header_size = std::atoll(value.c_str());
    if (key == "CompressedDataSize") compressed_size = std::atoll(value.c_str());
    if (key == "ElementDataFile") {
      data_file = value;
      data_offset = static_cast<std::uint64_t>(in.tellg());
      break;
    }
  }
  const auto quoted = [](const std::string& t) { return "\"" + t.substr(0, 64) + "\""; };
  require(data_file == metaio.data_file && compressed == metaio.compressed &&
              header_size == static_cast<long long>(metaio.header_size),
          path + ": MetaImage header not understood: ElementDataFile " + quoted(metaio.data_file) + ", CompressedData " +
              std::to_string(metaio.compressed) + ", HeaderSize " + std::to_string(metaio.header_size) +
              " to ITK, " + quoted(data_file) + ", " + std::to_string(compressed) + ", " +
              std::to_string(header_size) + " line by line");
  require(!data_file.empty(), path + ": MetaImage header without an ElementDataFile name");
  const std::string ldf = lower(data_file);

  std::string holder = path;
  std::uint64_t start = data_offset;
  std::uint64_t size = 0;
  if (ldf == "local") {
    size = file_size_or_throw(path, path);
  } else {
    fs::path external(data_file);
    if (external.is_relative()) external = fs::path(path).parent_path() / external;
    holder = external.string();
    require(fs::is_regular_file(external), path + ": data file " + holder + " does not exist");
    size = file_size_or_throw(path, holder);
    start = header_size < 0 ? 0 : static_cast<std::uint64_t>(header_size);
  }
  start = std::min(start, size);
  std::uint64_t available = size - start;
  if (compressed) {
    available = inflated_size(path, holder, start, compressed_size);
  } else if (header_size < 0 && ldf != "local") {
    available = size;  // HeaderSize = -1: the data is the last data_bytes of the file
  }
  require(available >= data_bytes, path + ": truncated voxel data: " + holder + " holds " +
                                       std::to_string(available) + " data bytes, the header needs " +
                                       std::to_string(data_bytes));
}

// The NRRD payload against the header, before anything is allocated (teem
// allocates the whole declared array first and only then finds the data
// short: a header declaring 1024^3 over a 38-byte gzip file took 1 GB of
// RSS). The header ends at the first empty line (attached data follows it)
// or at the end of a detached .nhdr; "data file" / "datafile" names the
// data relative to the header, "byte skip" bytes are skipped (-1: the data
// is the last bytes of the file), "line skip" lines too. raw: the file
// must hold the bytes; gzip: the stream is inflated once to count (zlib
// streams through a fixed buffer, so a bomb costs time, not memory).
// Lists, patterns, bzip2 and text encodings are left to teem.
void check_nrrd_payload(const std::string& path, std::uint64_t data_bytes) {
  std::ifstream in(path, std::ios::binary);
  require(in.good(), path + ": cannot open");
  std::string line, data_file, encoding = "raw";
  long long byte_skip = 0, line_skip = 0;
  std::uint64_t data_offset = 0;
  bool attached = true;
  constexpr std::streamoff kMaxHeader = 1 << 20;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) break;
    if (in.tellg() > kMaxHeader) return;
    if (line[0] == '#') continue;
    const std::size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string key = lower(line.substr(0, colon));
    std::string value = line.substr(colon + 1);
    if (!value.empty() && value[0] == '=') continue;  // key/value pairs ":="
    const std::size_t b = value.find_first_not_of(" \t");
    value = b == std::string::npos ? "" : value.substr(b);
    key.erase(std::remove(key.begin(), key.end(), ' '), key.end());
    if (key == "encoding") encoding = lower(value);
    if (key == "byteskip") byte_skip = std::atoll(value.c_str());
    if (key == "lineskip") line_skip = std::atoll(value.c_str());
    if (key == "datafile") {
      data_file = value;
      attached = false;
    }
  }
  if (attached) {
    data_offset = in.good() ? static_cast<std::uint64_t>(in.tellg()) : file_size_or_throw(path, path);
  }
  if (!attached && (lower(data_file).rfind("list", 0) == 0 || data_file.find('%') != std::string::npos ||
                    data_file.find(' ') != std::string::npos))
    return;
  if (line_skip != 0) return;
  const bool gzip = encoding == "gzip" || encoding == "gz";
  if (!(gzip || encoding == "raw")) return;
  std::string holder = path;
  if (!attached) {
    fs::path external(data_file);
    if (external.is_relative()) external = fs::path(path).parent_path() / external;
    holder = external.string();
    require(fs::is_regular_file(external), path + ": data file " + holder + " does not exist");
    data_offset = 0;
  }
  const std::uint64_t size = file_size_or_throw(path, holder);
  std::uint64_t available = 0;
  if (gzip) {
    if (byte_skip < 0) return;
    const std::uint64_t start = std::min(size, data_offset + static_cast<std::uint64_t>(byte_skip));
    available = inflated_size(path, holder, start, -1);
  } else if (byte_skip < 0) {
    available = size;
  } else {
    const std::uint64_t start = std::min(size, data_offset + static_cast<std::uint64_t>(byte_skip));
    available = size - start;
  }
  require(available >= data_bytes, path + ": truncated voxel data: " + holder + " holds " +
                                       std::to_string(available) + " data bytes" +
                                       (gzip ? " (after decompression)" : "") + ", the header needs " +
                                       std::to_string(data_bytes));
}

// Refuses NaN and infinite voxels, with their count: every view of such a
// volume would be NaN.
void check_finite(const std::string& path, const std::vector<float>& data) {
  std::size_t bad = 0, first = 0;
  for (std::size_t i = 0; i < data.size(); ++i)
    if (!std::isfinite(data[i])) {
      if (bad == 0) first = i;
      ++bad;
    }
  require(bad == 0, path + ": " + std::to_string(bad) + " non-finite voxel" + (bad == 1 ? "" : "s") +
                        " (NaN or infinite, or beyond float range), the first at index " + std::to_string(first));
}

// The direction matrix ITK reports (column a = grid axis a in LPS), padded
// with the identity for 2-D images, checked orthonormal: |D^T D - I| <=
// 1e-4 per entry (headers store directions with 6-7 digits; a sheared or
// scaled matrix is refused instead of rendered wrong).
std::array<double, 9> read_direction(const std::string& path, const itk::ImageIOBase& io, unsigned nd) {
  std::array<double, 9> d{1, 0, 0, 0, 1, 0, 0, 0, 1};
  const unsigned n = std::min(nd, 3u);
  for (unsigned c = 0; c < n; ++c) {
    const std::vector<double> col = io.GetDirection(c);
    for (unsigned r = 0; r < n && r < col.size(); ++r) d[3 * r + c] = col[r];
    for (unsigned r = n; r < 3; ++r) d[3 * r + c] = 0;
  }
  if (n < 3) {
    // A 2-D image: its third axis is the one orthogonal to the first two.
    const double x = d[3] * d[7] - d[6] * d[4], y = d[6] * d[1] - d[0] * d[7], z = d[0] * d[4] - d[3] * d[1];
    d[2] = x, d[5] = y, d[8] = z;
  }
  for (double v : d) require(std::isfinite(v), path + ": non-finite direction matrix");
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double g = 0;
      for (int r = 0; r < 3; ++r) g += d[3 * r + a] * d[3 * r + b];
      require(std::abs(g - (a == b ? 1.0 : 0.0)) <= 1e-4,
              path + ": the direction matrix is not orthonormal (axes " + std::to_string(a) + " and " +
                  std::to_string(b) + " give " + std::to_string(g) +
                  "); sheared or scaled grids are not supported");
    }
  return d;
}

// ITK's descriptions start with "itk::ERROR: NrrdImageIO(0x55d1...): " (the
// object address) and carry teem's multi-line error stack; drop the prefix
// and keep the rest on one line.
std::string itk_message(const itk::ExceptionObject& e) {
  std::string d = e.GetDescription();
  const std::size_t error = d.find("ERROR: ");
  if (error != std::string::npos) {
    const std::size_t close = d.find("): ", error);
    if (close != std::string::npos) d = d.substr(close + 3);
  }
  std::replace(d.begin(), d.end(), '\n', ' ');
  while (!d.empty() && d.back() == ' ') d.pop_back();
  return d;
}

}  // namespace

namespace {

// A DICOM series in a folder (see the header): GDCM's series helper lists
// the files of the one series there, ordered along the slice normal by
// ImagePositionPatient; ITK's series reader applies RescaleSlope /
// RescaleIntercept, takes the in-plane spacing from PixelSpacing, the slice
// spacing from the positions, the direction from ImageOrientationPatient
// (third column: the normal) and the origin from the first position.
Volume read_dicom_series(const std::string& path) {
  using SeriesImage = itk::Image<float, 3>;
  std::vector<std::string> uids, files;
  try {
    auto names = itk::GDCMSeriesFileNames::New();
    names->SetUseSeriesDetails(false);
    names->SetDirectory(path);
    uids = names->GetSeriesUIDs();
    if (uids.size() == 1) files = names->GetFileNames(uids.front());
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot list the DICOM series: " + itk_message(e));
  }
  require(!uids.empty(), path + ": a folder without a DICOM series (volumes are files; DICOM is a folder of slices)");
  if (uids.size() > 1) {
    std::string list;
    for (const auto& u : uids) list += (list.empty() ? "" : ", ") + u;
    throw Error(path + ": " + std::to_string(uids.size()) + " DICOM series in one folder (" + list +
                "); give a folder holding one");
  }
  require(!files.empty(), path + ": the DICOM series has no readable slice");

  auto io = itk::GDCMImageIO::New();
  try {
    io->SetFileName(files.front());
    io->ReadImageInformation();
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot read the DICOM header of " + files.front() + ": " + itk_message(e));
  }
  require(io->GetNumberOfComponents() == 1, path + ": colour DICOM images are not volumes");
  check_dims(path, {io->GetDimensions(0), io->GetNumberOfDimensions() > 1 ? io->GetDimensions(1) : 1,
                    static_cast<std::uint64_t>(files.size())});

  auto reader = itk::ImageSeriesReader<SeriesImage>::New();
  reader->SetImageIO(io);
  reader->SetFileNames(files);
  try {
    reader->Update();
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot read the DICOM series: " + itk_message(e));
  }
  const SeriesImage* image = reader->GetOutput();
  const auto size = image->GetLargestPossibleRegion().GetSize();
  Volume volume;
  std::array<std::uint64_t, 3> n{};
  for (int a = 0; a < 3; ++a) n[a] = size[a];
  check_dims(path, n);
  std::array<double, 9> d{};
  for (int a = 0; a < 3; ++a) {
    volume.dims[a] = static_cast<int>(size[a]);
    volume.spacing[a] = image->GetSpacing()[a];
    volume.origin[a] = image->GetOrigin()[a];
    for (int r = 0; r < 3; ++r) d[3 * r + a] = image->GetDirection()[r][a];
  }
  // One slice: its spacing along the normal is unknown to ITK (1): kept.
  check_spacing(path, volume.spacing);
  for (double v : d) require(std::isfinite(v), path + ": non-finite ImageOrientationPatient");
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double g = 0;
      for (int r = 0; r < 3; ++r) g += d[3 * r + a] * d[3 * r + b];
      require(std::abs(g - (a == b ? 1.0 : 0.0)) <= 1e-4,
              path + ": ImageOrientationPatient is not orthonormal; sheared series are not supported");
    }
  volume.direction = d;
  std::string folder = path;
  while (folder.size() > 1 && folder.back() == '/') folder.pop_back();
  volume.name = base_name(folder);
  std::string modality;
  itk::ExposeMetaData<std::string>(io->GetMetaDataDictionary(), "0008|0060", modality);
  modality.erase(std::remove(modality.begin(), modality.end(), ' '), modality.end());
  volume.modality = modality;
  const float* buffer = image->GetBufferPointer();
  volume.data.assign(buffer, buffer + volume.voxel_count());
  check_finite(path, volume.data);
  return volume;
}

}  // namespace

bool hounsfield_to_attenuation(Volume& volume, HuMode mode, double mu_water) {
  const bool apply = mode == HuMode::kOn || (mode == HuMode::kAuto && volume.modality == "CT");
  if (!apply) return false;
  require(std::isfinite(mu_water) && mu_water > 0, "mu_water must be finite and > 0");
  // mu = mu_water (1 + HU / 1000), air (HU = -1000) and below clamped to 0.
  for (float& v : volume.data) v = static_cast<float>(std::max(0.0, mu_water * (1.0 + v / 1000.0)));
  return true;
}

HuMode parse_hu_mode(const std::string& text) {
  const std::string t = lower(text);
  if (t == "auto") return HuMode::kAuto;
  if (t == "on") return HuMode::kOn;
  if (t == "off") return HuMode::kOff;
  throw Error("--hu: expected auto, on or off, got \"" + text + "\"");
}

Volume read_volume(const std::string& path) {
  {
    std::error_code ec;
    if (fs::is_directory(path, ec)) return read_dicom_series(path);
  }
  require_regular_file(path);
  const auto [format, io] = make_image_io(path);

  // CanReadFile checks the magic / header sanity (NRRD: "NRRD000x" line,
  // NIfTI: sizeof_hdr and magic, MetaImage: an NDims/ObjectType key).
  if (format == Format::kMeta) check_meta_ndims(path);
  require(io->CanReadFile(path.c_str()),
          path + ": not a readable " + format_name(format) + " file (bad or missing header)");
  io->SetFileName(path);
  if (format == Format::kNifti) check_nifti_orientation_fields(path);
  try {
    io->ReadImageInformation();
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot read header: " + itk_message(e));
  }

  const unsigned nd = io->GetNumberOfDimensions();
  require(nd >= 2, path + ": " + std::to_string(nd) + "-D image, expected a 3-D volume");
  for (unsigned a = 3; a < nd; ++a)
    require(io->GetDimensions(a) == 1,
            path + ": " + std::to_string(nd) + "-D image with size " +
                std::to_string(io->GetDimensions(a)) + " along axis " + std::to_string(a) +
                ", expected a 3-D volume");
  require(io->GetNumberOfComponents() == 1,
          path + ": " + std::to_string(io->GetNumberOfComponents()) +
              " components per voxel, expected a scalar volume");

  const auto component = io->GetComponentType();
  VoxelType type;
  switch (component) {
    case itk::IOComponentEnum::UCHAR: type = VoxelType::kUint8; break;
    case itk::IOComponentEnum::SHORT: type = VoxelType::kInt16; break;
    case itk::IOComponentEnum::USHORT: type = VoxelType::kUint16; break;
    case itk::IOComponentEnum::INT: type = VoxelType::kInt32; break;
    case itk::IOComponentEnum::FLOAT: type = VoxelType::kFloat32; break;
    case itk::IOComponentEnum::DOUBLE: type = VoxelType::kFloat64; break;
    default:
      throw Error(path + ": unsupported voxel type " +
                  itk::ImageIOBase::GetComponentTypeAsString(component) +
                  " (supported: uint8, int16, uint16, int32, float32, float64)");
  }

  std::array<std::uint64_t, 3> n{1, 1, 1};
  std::array<double, 3> spacing{1, 1, 1};
  for (unsigned a = 0; a < std::min(nd, 3u); ++a) {
    n[a] = io->GetDimensions(a);
    // ITK reports a positive spacing with the sign in the direction for
    // NRRD and NIfTI; a negative one left over (MetaImage ElementSpacing) is
    // a flipped axis: folded into the direction below.
    spacing[a] = io->GetSpacing(a);
  }
  check_dims(path, n);
  std::array<double, 9> direction = read_direction(path, *io, nd);
  for (int a = 0; a < 3; ++a)
    if (spacing[a] < 0) {
      spacing[a] = -spacing[a];
      for (int r = 0; r < 3; ++r) direction[3 * r + a] = -direction[3 * r + a];
    }
  check_spacing(path, spacing);

  Volume volume;
  volume.dims = {static_cast<int>(n[0]), static_cast<int>(n[1]), static_cast<int>(n[2])};
  volume.spacing = spacing;
  volume.direction = direction;
  for (unsigned a = 0; a < std::min(nd, 3u); ++a) volume.origin[a] = io->GetOrigin(a);
  volume.name = base_name(path);
  const std::size_t count = volume.voxel_count();
  const std::size_t width = io->GetComponentSize();
  if (format == Format::kNifti) check_nifti_file(path, std::min(nd, 3u), count);
  if (format == Format::kMeta) check_meta_payload(path, count * width, metaio_header(path, *io));
  if (format == Format::kNrrd) check_nrrd_payload(path, count * width);

  // ITK reads into the buffer in native byte order; the region must be set
  // (ImageFileReader normally does it) or some IOs read nothing.
  itk::ImageIORegion region(nd);
  for (unsigned a = 0; a < nd; ++a) {
    region.SetIndex(a, 0);
    region.SetSize(a, io->GetDimensions(a));
  }
  io->SetIORegion(region);
  std::vector<unsigned char> raw(count * width);
  try {
    io->Read(raw.data());
  } catch (const itk::ExceptionObject& e) {
    throw Error(path + ": cannot read voxel data: " + itk_message(e));
  }

  volume.data.resize(count);
  convert(type, raw.data(), count, volume.data.data());
  check_finite(path, volume.data);
  return volume;
}

std::string parse_voxel_type_name(const std::string& text) {
  const std::string t = lower(text);
  if (t == "uint8" || t == "u8" || t == "uchar") return "uint8";
  if (t == "int16" || t == "i16" || t == "short") return "int16";
  if (t == "uint16" || t == "u16" || t == "ushort") return "uint16";
  if (t == "float32" || t == "f32" || t == "float") return "float32";
  if (t == "int32" || t == "i32" || t == "int") return "int32";
  if (t == "float64" || t == "f64" || t == "double") return "float64";
  throw Error("unsupported voxel type " + text + " (supported: uint8, int16, uint16, int32, float32, float64)");
}

std::size_t voxel_type_bytes(const std::string& type) {
  const std::string t = parse_voxel_type_name(type);
  if (t == "uint8") return 1;
  if (t == "float32" || t == "int32") return 4;
  if (t == "float64") return 8;
  return 2;
}

std::array<int, 3> parse_dims(const std::string& text, const std::string& what) {
  std::array<int, 3> dims{0, 0, 0};
  std::size_t pos = 0;
  for (int a = 0; a < 3; ++a) {
    std::size_t end = pos;
    while (end < text.size() && std::isdigit(static_cast<unsigned char>(text[end]))) ++end;
    const bool last = a == 2;
    const bool sep_ok = last ? end == text.size()
                             : end < text.size() && (text[end] == 'x' || text[end] == 'X' || text[end] == ',');
    require(end > pos && end - pos <= 9 && sep_ok,
            what + ": expected three sizes like 256x256x113, got \"" + text + "\"");
    dims[a] = std::stoi(text.substr(pos, end - pos));
    require(dims[a] >= 1 && dims[a] <= kMaxVolumeDim,
            what + ": size " + std::to_string(dims[a]) + " out of [1, " + std::to_string(kMaxVolumeDim) + "]");
    pos = end + 1;
  }
  return dims;
}

std::array<double, 3> parse_spacing(const std::string& text, const std::string& what) {
  std::vector<double> values;
  std::size_t pos = 0;
  while (true) {
    const std::size_t comma = text.find(',', pos);
    const std::string item = text.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    require(used > 0 && used == item.size(), what + ": \"" + text + "\" is not a number or x,y,z");
    values.push_back(v);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  require(values.size() == 1 || values.size() == 3,
          what + ": expected one value or three (x,y,z), got \"" + text + "\"");
  std::array<double, 3> s{values[0], values[0], values[0]};
  if (values.size() == 3) s = {values[0], values[1], values[2]};
  for (double v : s) require(std::isfinite(v) && v > 0, what + ": spacing must be finite and > 0, got \"" + text + "\"");
  return s;
}

RawVolumeSpec parse_raw_spec(const std::string& dims, const std::string& type, const std::string& endian,
                             const std::string& spacing, std::size_t header_bytes) {
  RawVolumeSpec spec;
  spec.dims = parse_dims(dims);
  spec.type = parse_voxel_type_name(type);
  const std::string e = lower(endian);
  require(e == "little" || e == "big", "endian: expected \"little\" or \"big\", got \"" + endian + "\"");
  spec.big_endian = e == "big";
  spec.spacing = parse_spacing(spacing);
  spec.header_bytes = header_bytes;
  return spec;
}

Volume read_raw_volume(const std::string& path, const RawVolumeSpec& spec) {
  require_regular_file(path);
  std::string type_name;
  try {
    type_name = parse_voxel_type_name(spec.type);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  const VoxelType type = voxel_type_of(type_name);
  const std::size_t width = voxel_type_bytes(type_name);
  std::array<std::uint64_t, 3> n{};
  for (int a = 0; a < 3; ++a) {
    require(spec.dims[a] >= 1, path + ": absurd dims, size " + std::to_string(spec.dims[a]) +
                                   " along axis " + "xyz"[a] + " (must be >= 1)");
    n[a] = static_cast<std::uint64_t>(spec.dims[a]);
  }
  check_dims(path, n);
  check_spacing(path, spec.spacing);

  const std::uint64_t count = n[0] * n[1] * n[2];
  const std::uint64_t data_bytes = count * width;
  std::error_code ec;
  const std::uint64_t file_bytes = fs::file_size(path, ec);
  require(!ec, path + ": cannot get file size: " + ec.message());
  require(spec.header_bytes <= std::numeric_limits<std::uint64_t>::max() - data_bytes &&
              file_bytes == spec.header_bytes + data_bytes,
          path + ": file is " + std::to_string(file_bytes) + " bytes, expected " +
              std::to_string(spec.header_bytes) + " header + " + std::to_string(count) + " voxels x " +
              std::to_string(width) + " bytes = " + std::to_string(spec.header_bytes + data_bytes));

  std::ifstream in(path, std::ios::binary);
  require(in.good(), path + ": cannot open");
  in.seekg(static_cast<std::streamoff>(spec.header_bytes));
  std::vector<unsigned char> raw(data_bytes);
  in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(data_bytes));
  require(static_cast<std::uint64_t>(in.gcount()) == data_bytes,
          path + ": read only " + std::to_string(in.gcount()) + " of " + std::to_string(data_bytes) +
              " data bytes");

  const bool native_big = std::endian::native == std::endian::big;
  if (width > 1 && spec.big_endian != native_big) swap_bytes(raw.data(), count, width);

  Volume volume;
  volume.dims = spec.dims;
  volume.spacing = spec.spacing;
  volume.name = base_name(path);
  volume.data.resize(count);
  convert(type, raw.data(), count, volume.data.data());
  check_finite(path, volume.data);
  return volume;
}

}  // namespace fwvr
