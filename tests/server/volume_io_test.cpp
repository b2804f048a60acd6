#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <unistd.h>
#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "common/error.h"
#include "server/volume_io.h"

using namespace fwvr;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

using fwvr::testing::Bytes;
using fwvr::testing::error_of;
using fwvr::testing::TempDir;
using fwvr::testing::write_file;

namespace {

Bytes cat(const std::string& text, const Bytes& data = {}) {
  Bytes b(text.begin(), text.end());
  b.insert(b.end(), data.begin(), data.end());
  return b;
}

// A complete gzip stream of `bytes` (zlib's gzip wrapper, level 6).
Bytes gzip(const Bytes& bytes) {
  z_stream zs{};
  REQUIRE(deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) == Z_OK);
  Bytes out(deflateBound(&zs, bytes.size()) + 32);
  zs.next_in = const_cast<unsigned char*>(bytes.data());
  zs.avail_in = static_cast<uInt>(bytes.size());
  zs.next_out = out.data();
  zs.avail_out = static_cast<uInt>(out.size());
  REQUIRE(deflate(&zs, Z_FINISH) == Z_STREAM_END);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

Bytes head(const Bytes& b, std::size_t n) { return Bytes(b.begin(), b.begin() + static_cast<long>(n)); }

// The test volume: 5 x 4 x 3 voxels, anisotropic spacing, int16 values with
// both signs so a wrong byte order or signedness shows.
constexpr int kNx = 5, kNy = 4, kNz = 3;
constexpr std::size_t kCount = kNx * kNy * kNz;
const std::array<double, 3> kSpacing{0.5, 0.75, 2.5};

int value_at(std::size_t index) { return static_cast<int>(index) * 517 - 15000; }  // -15000 .. 15503

template <typename T>
Bytes encode(bool big_endian, const std::function<T(std::size_t)>& f) {
  Bytes b(kCount * sizeof(T));
  for (std::size_t i = 0; i < kCount; ++i) {
    T v = f(i);
    unsigned char* p = b.data() + i * sizeof(T);
    std::memcpy(p, &v, sizeof(T));
    if (big_endian) std::reverse(p, p + sizeof(T));  // test host is little-endian (x86-64)
  }
  return b;
}

Bytes int16_data(bool big_endian) {
  return encode<std::int16_t>(big_endian, [](std::size_t i) { return static_cast<std::int16_t>(value_at(i)); });
}

void check_test_volume(const Volume& v, float scale = 1.f, float offset = 0.f) {
  REQUIRE(v.dims == std::array<int, 3>{kNx, kNy, kNz});
  REQUIRE(v.data.size() == kCount);
  for (int a = 0; a < 3; ++a) CHECK(v.spacing[a] == Approx(kSpacing[a]).epsilon(1e-6));
  for (std::size_t i = 0; i < kCount; ++i) {
    INFO("voxel " << i);
    REQUIRE(v.data[i] == static_cast<float>(value_at(i)) * scale + offset);
  }
}

std::string nrrd_header(const std::string& type, const std::string& endian, const std::string& encoding,
                        const std::string& sizes = "5 4 3", const std::string& spacings = "0.5 0.75 2.5",
                        const std::string& data_file = "") {
  std::string h = "NRRD0004\n# fwvr test\ntype: " + type + "\ndimension: " +
                  std::to_string(std::count(sizes.begin(), sizes.end(), ' ') + 1) + "\nsizes: " + sizes +
                  "\nspacings: " + spacings + "\nendian: " + endian + "\nencoding: " + encoding + "\n";
  if (!data_file.empty()) return h + "data file: " + data_file + "\n";
  return h + "\n";  // attached: a blank line ends the header
}

// NIfTI-1 single-file header (348 bytes + 4 extension bytes, data at 352).
// Offsets from nifti1.h.
Bytes nifti_header(std::int16_t datatype, std::int16_t bitpix, std::array<std::int16_t, 3> dims,
                   std::array<float, 3> pixdim, float slope = 1.f, float inter = 0.f) {
  Bytes h(352, 0);
  auto put = [&](std::size_t off, const auto& v) { std::memcpy(h.data() + off, &v, sizeof(v)); };
  put(0, std::int32_t{348});
  const std::int16_t dim[8] = {3, dims[0], dims[1], dims[2], 1, 1, 1, 1};
  put(40, dim);
  put(70, datatype);
  put(72, bitpix);
  const float pd[8] = {1.f, pixdim[0], pixdim[1], pixdim[2], 0, 0, 0, 0};
  put(76, pd);
  put(108, 352.f);    // vox_offset
  put(112, slope);    // scl_slope
  put(116, inter);    // scl_inter
  h[123] = 2;         // xyzt_units: mm
  put(252, std::int16_t{0});  // qform_code: none (voxel grid, pixdim spacing)
  put(254, std::int16_t{0});  // sform_code
  std::memcpy(h.data() + 344, "n+1\0", 4);
  return h;
}

std::string mha_header(const std::string& element_type, bool msb, const std::string& data_file,
                       const std::string& dims = "5 4 3", const std::string& spacing = "0.5 0.75 2.5") {
  return "ObjectType = Image\nNDims = " + std::to_string(std::count(dims.begin(), dims.end(), ' ') + 1) +
         "\nBinaryData = True\nBinaryDataByteOrderMSB = " + (msb ? "True" : "False") +
         "\nCompressedData = False\nDimSize = " + dims + "\nElementSpacing = " + spacing +
         "\nElementType = " + element_type + "\nElementDataFile = " + data_file + "\n";
}

// The message of the fwvr::Error thrown by f, or "" when none is thrown.
// Any other exception type escapes and fails the test.
// Requires that reading `path` raises fwvr::Error naming the file; returns
// the message for further checks.
std::string read_error(const std::string& path) {
  const std::string msg = error_of([&] { read_volume(path); });
  INFO("path " << path << " -> \"" << msg << "\"");
  CHECK_FALSE(msg.empty());
  CHECK_THAT(msg, Contains(fs::path(path).filename().string()));
  return msg;
}

}  // namespace

TEST_CASE("NRRD attached raw and detached gzip big-endian read back exactly", "[volume_io]") {
  TempDir tmp("fwvr_volume_io", "nrrd");
  const std::string attached = tmp / "vol.nrrd";
  write_file(attached, cat(nrrd_header("short", "little", "raw"), int16_data(false)));
  Volume v = read_volume(attached);
  check_test_volume(v);
  CHECK(v.name == "vol.nrrd");

  const std::string detached = tmp / "vol.nhdr";
  write_file(detached, cat(nrrd_header("int16", "big", "gzip", "5 4 3", "0.5 0.75 2.5", "vol.raw.gz")));
  write_file(tmp / "vol.raw.gz", gzip(int16_data(true)));
  check_test_volume(read_volume(detached));

  // Spacing given as space directions (the NRRD way with an orientation):
  // ITK reports the length of each direction vector.
  const std::string directions = tmp / "dir.nrrd";
  write_file(directions,
             cat("NRRD0005\ntype: short\ndimension: 3\nspace: left-posterior-superior\nsizes: 5 4 3\n"
                 "space directions: (0.5,0,0) (0,0.75,0) (0,0,2.5)\nendian: little\nencoding: raw\n\n",
                 int16_data(false)));
  check_test_volume(read_volume(directions));

  // The other accepted types, through NRRD.
  const std::string u8 = tmp / "u8.nrrd";
  write_file(u8, cat(nrrd_header("uchar", "little", "raw"),
                     encode<std::uint8_t>(false, [](std::size_t i) { return static_cast<std::uint8_t>(i * 4); })));
  Volume vu8 = read_volume(u8);
  for (std::size_t i = 0; i < kCount; ++i) REQUIRE(vu8.data[i] == static_cast<float>(i * 4));
  const std::string u16 = tmp / "u16.nrrd";
  write_file(u16, cat(nrrd_header("ushort", "big", "raw"),
                      encode<std::uint16_t>(true, [](std::size_t i) { return static_cast<std::uint16_t>(65535 - i * 1000); })));
  Volume vu16 = read_volume(u16);
  for (std::size_t i = 0; i < kCount; ++i) REQUIRE(vu16.data[i] == static_cast<float>(65535 - i * 1000));
  const std::string f32 = tmp / "f32.nrrd";
  write_file(f32, cat(nrrd_header("float", "big", "gzip"),
                      gzip(encode<float>(true, [](std::size_t i) { return 0.25f * static_cast<float>(i) - 3.f; }))));
  Volume vf = read_volume(f32);
  for (std::size_t i = 0; i < kCount; ++i) REQUIRE(vf.data[i] == 0.25f * static_cast<float>(i) - 3.f);
}

TEST_CASE("NIfTI .nii and .nii.gz read back exactly, with scl_slope/scl_inter", "[volume_io]") {
  TempDir tmp("fwvr_volume_io", "nifti");
  const Bytes file = cat("", nifti_header(4, 16, {kNx, kNy, kNz}, {0.5f, 0.75f, 2.5f}));
  Bytes whole = file;
  const Bytes data = int16_data(false);
  whole.insert(whole.end(), data.begin(), data.end());
  write_file(tmp / "vol.nii", whole);
  write_file(tmp / "vol.nii.gz", gzip(whole));
  check_test_volume(read_volume(tmp / "vol.nii"));
  check_test_volume(read_volume(tmp / "vol.nii.gz"));

  // Negative pixdim (a flipped axis in old writers): ITK reports |pixdim|.
  Bytes flipped = nifti_header(4, 16, {kNx, kNy, kNz}, {-0.5f, 0.75f, 2.5f});
  flipped.insert(flipped.end(), data.begin(), data.end());
  write_file(tmp / "flip.nii", flipped);
  check_test_volume(read_volume(tmp / "flip.nii"));

  // scl_slope 0.5, scl_inter 100: ITK rescales and reports float voxels.
  Bytes scaled = nifti_header(4, 16, {kNx, kNy, kNz}, {0.5f, 0.75f, 2.5f}, 0.5f, 100.f);
  scaled.insert(scaled.end(), data.begin(), data.end());
  write_file(tmp / "scaled.nii.gz", gzip(scaled));
  check_test_volume(read_volume(tmp / "scaled.nii.gz"), 0.5f, 100.f);
  // scl_slope 0 means "no scaling" in NIfTI-1, but ITK 5.2 takes it as 1 and
  // still adds scl_inter. Kept as ITK does it (rare files); this pins it.
  Bytes unscaled = nifti_header(4, 16, {kNx, kNy, kNz}, {0.5f, 0.75f, 2.5f}, 0.f, 5.f);
  unscaled.insert(unscaled.end(), data.begin(), data.end());
  write_file(tmp / "unscaled.nii", unscaled);
  check_test_volume(read_volume(tmp / "unscaled.nii"), 1.f, 5.f);

  // dim[0] = 4 with nt = 1 is a 3-D volume.
  Bytes four = nifti_header(4, 16, {kNx, kNy, kNz}, {0.5f, 0.75f, 2.5f});
  four[40] = 4;
  four.insert(four.end(), data.begin(), data.end());
  write_file(tmp / "four.nii", four);
  check_test_volume(read_volume(tmp / "four.nii"));

  // Big-endian NIfTI (sizeof_hdr reads 348 only when swapped).
  Bytes be = nifti_header(4, 16, {kNx, kNy, kNz}, {0.5f, 0.75f, 2.5f});
  auto swap_field = [&](std::size_t offset, std::size_t width, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) std::reverse(be.begin() + static_cast<long>(offset + i * width),
                                                     be.begin() + static_cast<long>(offset + (i + 1) * width));
  };
  swap_field(0, 4, 1);    // sizeof_hdr
  swap_field(40, 2, 8);   // dim
  swap_field(70, 2, 2);   // datatype, bitpix
  swap_field(76, 4, 11);  // pixdim, vox_offset, scl_slope, scl_inter
  const Bytes be_data = int16_data(true);
  be.insert(be.end(), be_data.begin(), be_data.end());
  write_file(tmp / "be.nii.gz", gzip(be));
  check_test_volume(read_volume(tmp / "be.nii.gz"));
}

TEST_CASE("MetaImage .mha and .mhd + raw read back exactly", "[volume_io]") {
  TempDir tmp("fwvr_volume_io", "meta");
  write_file(tmp / "vol.mha", cat(mha_header("MET_SHORT", false, "LOCAL"), int16_data(false)));
  check_test_volume(read_volume(tmp / "vol.mha"));
  write_file(tmp / "vol.mhd", cat(mha_header("MET_SHORT", true, "vol.raw")));
  write_file(tmp / "vol.raw", int16_data(true));
  check_test_volume(read_volume(tmp / "vol.mhd"));
}

TEST_CASE("2-D files read as one slice", "[volume_io]") {
  TempDir tmp("fwvr_volume_io", "2d");
  const std::string path = tmp / "slice.nrrd";
  const Bytes data = int16_data(false);
  write_file(path, cat(nrrd_header("short", "little", "raw", "20 3", "0.5 0.75"), data));
  Volume v = read_volume(path);
  CHECK(v.dims == std::array<int, 3>{20, 3, 1});
  CHECK(v.spacing == std::array<double, 3>{0.5, 0.75, 1.0});
  for (std::size_t i = 0; i < kCount; ++i) REQUIRE(v.data[i] == static_cast<float>(value_at(i)));
}

TEST_CASE("raw volumes with explicit dims, type, byte order and header", "[volume_io]") {
  TempDir tmp("fwvr_volume_io", "raw");
  const std::string path = tmp / "vol.raw";
  write_file(path, cat("HDR!xyz", int16_data(true)));  // 7 bytes to skip
  RawVolumeSpec spec = parse_raw_spec("5x4x3", "int16", "big", "0.5,0.75,2.5", 7);
  check_test_volume(read_raw_volume(path, spec));

  write_file(tmp / "le.raw", int16_data(false));
  spec = parse_raw_spec("5x4x3", "short", "little", "0.5,0.75,2.5");
  check_test_volume(read_raw_volume(tmp / "le.raw", spec));

  CHECK(parse_dims("256x256x113") == std::array<int, 3>{256, 256, 113});
  CHECK(parse_dims("188,256,190") == std::array<int, 3>{188, 256, 190});
  CHECK(parse_spacing("0.88") == std::array<double, 3>{0.88, 0.88, 0.88});
  CHECK(parse_spacing("1,1,2") == std::array<double, 3>{1, 1, 2});
  CHECK(parse_voxel_type_name("U16") == "uint16");
  CHECK(voxel_type_bytes("float") == 4);
  for (const char* bad : {"", "256x256", "256x256x", "0x1x1", "5000x1x1", "1x1x1x1", "axbxc", "-1x2x3"})
    CHECK_THROWS_AS(parse_dims(bad), Error);
  for (const char* bad : {"", "0", "-1", "1,2", "nan", "inf", "1,1,1,1", "1mm"})
    CHECK_THROWS_AS(parse_spacing(bad), Error);
  CHECK_THAT(error_of([] { parse_voxel_type_name("int64"); }), Contains("unsupported voxel type int64"));
  CHECK(parse_voxel_type_name("i32") == "int32");
  CHECK(voxel_type_bytes("double") == 8);
  CHECK_THROWS_AS(parse_raw_spec("5x4x3", "int16", "middle"), Error);
}

TEST_CASE("raw volume errors name the file", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "raw_errors");
  const std::string path = tmp / "vol.raw";
  write_file(path, int16_data(false));
  RawVolumeSpec spec = parse_raw_spec("5x4x3", "int16");
  auto raw_error = [&](const RawVolumeSpec& s, const std::string& p) {
    const std::string msg = error_of([&] { read_raw_volume(p, s); });
    INFO(msg);
    CHECK_THAT(msg, Contains(fs::path(p).filename().string()));
    return msg;
  };
  CHECK_THAT(raw_error(spec, tmp / "missing.raw"), Contains("no such file"));
  RawVolumeSpec big = spec;
  big.dims = {5, 4, 4};
  CHECK_THAT(raw_error(big, path), Contains("expected"));
  RawVolumeSpec headered = spec;
  headered.header_bytes = 1;
  CHECK_THAT(raw_error(headered, path), Contains("120 bytes"));
  RawVolumeSpec wrong_type = spec;
  wrong_type.type = "complex";
  CHECK_THAT(raw_error(wrong_type, path), Contains("unsupported voxel type complex"));
  RawVolumeSpec absurd = spec;
  absurd.dims = {4096, 4096, 4096};  // every size allowed, the product is not
  CHECK_THAT(raw_error(absurd, path), Contains("absurd dims"));
  absurd.dims = {0, 4, 3};
  CHECK_THAT(raw_error(absurd, path), Contains("absurd dims"));
  RawVolumeSpec bad_spacing = spec;
  bad_spacing.spacing = {1, 0, 1};
  CHECK_THAT(raw_error(bad_spacing, path), Contains("spacing"));
}

TEST_CASE("missing files, missing data files, unknown extensions", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "missing");
  for (const char* name : {"none.nrrd", "none.nhdr", "none.nii", "none.nii.gz", "none.mha", "none.mhd"})
    CHECK_THAT(read_error(tmp / name), Contains("no such file"));
  CHECK_THAT(read_error(tmp.dir.string()), Contains("a folder without a DICOM series"));

  write_file(tmp / "lost.nhdr", cat(nrrd_header("short", "little", "raw", "5 4 3", "1 1 1", "lost.raw")));
  read_error(tmp / "lost.nhdr");
  write_file(tmp / "lost.mhd", cat(mha_header("MET_SHORT", false, "lost.raw")));
  read_error(tmp / "lost.mhd");

  write_file(tmp / "vol.vol", int16_data(false));
  CHECK_THAT(read_error(tmp / "vol.vol"), Contains("unknown volume file extension"));
  write_file(tmp / "vol.raw", int16_data(false));
  CHECK_THAT(read_error(tmp / "vol.raw"), Contains("read_raw_volume"));
  // Uppercase extensions are fine.
  write_file(tmp / "UP.NRRD", cat(nrrd_header("short", "little", "raw"), int16_data(false)));
  check_test_volume(read_volume(tmp / "UP.NRRD"));
}

TEST_CASE("corrupt headers", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "corrupt");
  write_file(tmp / "junk.nrrd", cat("this is not a nrrd file\n"));
  read_error(tmp / "junk.nrrd");
  write_file(tmp / "junk.nii", cat(std::string(400, 'x')));
  read_error(tmp / "junk.nii");
  write_file(tmp / "junk.nii.gz", gzip(cat(std::string(400, 'x'))));
  read_error(tmp / "junk.nii.gz");
  write_file(tmp / "notgz.nii.gz", cat(std::string(400, 'x')));
  read_error(tmp / "notgz.nii.gz");
  write_file(tmp / "junk.mha", cat("hello\n"));
  read_error(tmp / "junk.mha");
  write_file(tmp / "empty.nrrd", {});
  read_error(tmp / "empty.nrrd");
  // A NRRD header whose sizes field is not numeric.
  write_file(tmp / "sizes.nrrd", cat(nrrd_header("short", "little", "raw", "5 four 3"), int16_data(false)));
  read_error(tmp / "sizes.nrrd");
}

// Headers on which ITK 5.2's own readers ended the process (found by
// tests/fuzz volume_nifti and volume_mha; the fuzzers' inputs are in
// tests/fuzz/corpus/). Before fwvr's pre-checks this test case died: SIGABRT
// in vnl_svd, SIGFPE in MetaImage::ReadStream.
TEST_CASE("NIfTI and MetaImage headers that crashed ITK 5.2 are refused before ITK reads them",
          "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "itkcrash");
  const Bytes le = int16_data(false);
  // NIfTI: niftilib takes the byte order from dim[0] (3: native) whatever
  // sizeof_hdr says; with a foreign sizeof_hdr fwvr used to read the header
  // swapped, so NaN srow fields looked finite, and ITK's vnl_svd aborted on
  // the sform.
  Bytes nii = nifti_header(4, 16, {kNx, kNy, kNz}, {1, 1, 1});
  auto put = [&](std::size_t off, const auto& v) { std::memcpy(nii.data() + off, &v, sizeof(v)); };
  put(0, std::int32_t{0x0027015c});  // the fuzzer's sizeof_hdr
  put(252, std::int16_t{4});         // qform_code
  put(254, std::int16_t{3});         // sform_code
  const float nan = std::nanf("");
  const float srow[12] = {1, 0, 0, 0, nan, nan, 0, 0, 0, 0, 1, 0};
  put(280, srow);
  nii.insert(nii.end(), le.begin(), le.end());
  write_file(tmp / "sizeof_hdr.nii", nii);
  CHECK_THAT(read_error(tmp / "sizeof_hdr.nii"), Contains("sizeof_hdr"));
  // The same header with sizeof_hdr = 348: the NaN is seen as such.
  put(0, std::int32_t{348});
  write_file(tmp / "nan_srow.nii", nii);
  CHECK_THAT(read_error(tmp / "nan_srow.nii"), Contains("non-finite NIfTI srow"));
  // Finite but huge orientation values: ITK's vnl_svd did not return on
  // srow and quaternion fields of 1e35..1e38 (the fuzzer's hang).
  const float huge[12] = {3e37f, 1e35f, 0, 0, 0, 2e38f, 0, 0, 0, 0, 1e36f, 0};
  put(280, huge);
  write_file(tmp / "huge_srow.nii", nii);
  CHECK_THAT(read_error(tmp / "huge_srow.nii"), Contains("beyond 1e9"));
  put(280, srow);
  put(256, 5e36f);  // quatern_b
  write_file(tmp / "huge_quatern.nii", nii);
  CHECK_THAT(read_error(tmp / "huge_quatern.nii"), Contains("quatern_b..qoffset_z[0]"));
  put(256, 0.f);
  // dim[0] outside 1..7 in both byte orders.
  put(40, std::int16_t{0});
  write_file(tmp / "dim0.nii", nii);
  CHECK_THAT(read_error(tmp / "dim0.nii"), Contains("dim[0]"));

  // MetaImage: a file name pattern whose step works out to 0 ((max - min) /
  // DimSize[last] = 1 / 3) made MetaIO divide by zero; file lists are
  // refused too.
  for (const std::string data_file : {"slice%d.raw 1 2", "slice%03d.raw", "LIST", "LIST 2D"}) {
    INFO(data_file);
    write_file(tmp / "pattern.mhd", cat(mha_header("MET_SHORT", false, data_file)));
    CHECK_THAT(read_error(tmp / "pattern.mhd"), Contains("file list or pattern"));
  }
  // MetaIO ends a key at a NUL byte and also takes ':' as the separator:
  // the pattern is seen as MetaIO sees it, not as a line parser would.
  std::string nul_key = mha_header("MET_SHORT", false, "slice%d.raw 1 2");
  nul_key.replace(nul_key.find("ElementDataFile"), 15, std::string("ElementDataFile\0\0\0", 18));
  write_file(tmp / "nul.mhd", cat(nul_key));
  CHECK_THAT(read_error(tmp / "nul.mhd"), Contains("file list or pattern"));
  std::string colon = mha_header("MET_SHORT", false, "slice%d.raw 1 2");
  colon.replace(colon.find("ElementDataFile ="), 17, "ElementDataFile :");
  write_file(tmp / "colon.mhd", cat(colon));
  CHECK_THAT(read_error(tmp / "colon.mhd"), Contains("file list or pattern"));
  // An empty ElementDataFile over a compressed block: MetaIO took the
  // block's size from a failed stream and asked new[] for 2^63 bytes
  // (std::bad_alloc out of read_volume without ASan).
  const std::string empty = "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
                            "CompressedData = True\nDimSize = 5 4 3\nElementSpacing = 0.5 0.75 2.5\n"
                            "ElementType = MET_SHORT\nElementDataFile = \n";
  write_file(tmp / "empty.mha", cat(empty + std::string(40, 'x')));
  CHECK_THAT(read_error(tmp / "empty.mha"), Contains("without an ElementDataFile"));
  // CompressedData as MetaIO reads it ('T...' is true) but not as "True":
  // the two readings differ, refused rather than checked by the wrong one.
  std::string t = mha_header("MET_SHORT", false, "LOCAL");
  t.replace(t.find("CompressedData = False"), 22, "CompressedData = T");
  write_file(tmp / "t.mha", cat(t, le));
  CHECK_THAT(read_error(tmp / "t.mha"), Contains("not understood"));
  // A huge NDims: MetaIO read its per-axis arrays for more than 35 s (15 s
  // and still reading, for both headers below, before the check).
  std::string ndims = mha_header("MET_SHORT", false, "LOCAL");
  ndims.replace(ndims.find("NDims = 3"), 9, "NDims = " + std::string(120, '6'));
  write_file(tmp / "ndims.mha", cat(ndims, le));
  CHECK_THAT(read_error(tmp / "ndims.mha"), Contains("NDims"));
  // Also when MetaIO would find it: a NUL after the key, ':' and the value on the next line.
  ndims = mha_header("MET_SHORT", false, "LOCAL");
  ndims.replace(ndims.find("NDims = 3"), 9, std::string("NDims\0 :\n 3000000000", 20));
  write_file(tmp / "ndims.mha", cat(ndims, le));
  CHECK_THAT(read_error(tmp / "ndims.mha"), Contains("NDims"));
}

TEST_CASE("truncated voxel data is detected in every format", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "truncated");
  const Bytes le = int16_data(false);
  const Bytes be = int16_data(true);
  const Bytes short_le = head(le, le.size() - 10);

  // NRRD attached raw, 10 bytes short.
  write_file(tmp / "raw.nrrd", cat(nrrd_header("short", "little", "raw"), short_le));
  read_error(tmp / "raw.nrrd");
  // NRRD detached raw, 10 bytes short.
  write_file(tmp / "raw.nhdr", cat(nrrd_header("short", "little", "raw", "5 4 3", "1 1 1", "raw.raw")));
  write_file(tmp / "raw.raw", short_le);
  read_error(tmp / "raw.nhdr");
  // NRRD gzip: a complete gzip stream of too few bytes, and a gzip stream cut off.
  write_file(tmp / "short.nhdr", cat(nrrd_header("short", "big", "gzip", "5 4 3", "1 1 1", "short.raw.gz")));
  write_file(tmp / "short.raw.gz", gzip(head(be, be.size() - 10)));
  read_error(tmp / "short.nhdr");
  const Bytes gz = gzip(be);
  write_file(tmp / "cut.nhdr", cat(nrrd_header("short", "big", "gzip", "5 4 3", "1 1 1", "cut.raw.gz")));
  write_file(tmp / "cut.raw.gz", head(gz, gz.size() / 2));
  read_error(tmp / "cut.nhdr");

  // NIfTI: short .nii, short but complete .nii.gz, cut .nii.gz.
  Bytes nii = nifti_header(4, 16, {kNx, kNy, kNz}, {1, 1, 1});
  nii.insert(nii.end(), le.begin(), le.end());
  write_file(tmp / "short.nii", head(nii, nii.size() - 10));
  read_error(tmp / "short.nii");
  write_file(tmp / "short.nii.gz", gzip(head(nii, nii.size() - 10)));
  read_error(tmp / "short.nii.gz");
  const Bytes nii_gz = gzip(nii);
  write_file(tmp / "cut.nii.gz", head(nii_gz, nii_gz.size() - 30));
  read_error(tmp / "cut.nii.gz");

  // MetaImage attached and detached.
  write_file(tmp / "short.mha", cat(mha_header("MET_SHORT", false, "LOCAL"), short_le));
  read_error(tmp / "short.mha");
  write_file(tmp / "short.mhd", cat(mha_header("MET_SHORT", false, "short_mhd.raw")));
  write_file(tmp / "short_mhd.raw", short_le);
  read_error(tmp / "short.mhd");
  // MetaImage zlib-compressed, the compressed block cut short.
  Bytes z(compressBound(le.size()));
  uLongf z_size = z.size();
  REQUIRE(compress2(z.data(), &z_size, le.data(), le.size(), 6) == Z_OK);
  z.resize(z_size);
  const std::string zheader = "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
                              "CompressedData = True\nCompressedDataSize = " + std::to_string(z.size()) +
                              "\nDimSize = 5 4 3\nElementSpacing = 0.5 0.75 2.5\nElementType = MET_SHORT\n"
                              "ElementDataFile = LOCAL\n";
  write_file(tmp / "z.mha", cat(zheader, z));
  check_test_volume(read_volume(tmp / "z.mha"));
  write_file(tmp / "zcut.mha", cat(zheader, head(z, z.size() / 2)));
  read_error(tmp / "zcut.mha");
}

TEST_CASE("unsupported voxel types, components and dimensions", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "types");
  const Bytes zeros(kCount * 8, 0);
  write_file(tmp / "int64.nrrd", cat(nrrd_header("int64", "little", "raw"), zeros));
  CHECK_THAT(read_error(tmp / "int64.nrrd"), Contains("unsupported voxel type"));
  write_file(tmp / "uint32.nrrd", cat(nrrd_header("uint", "little", "raw"), head(zeros, kCount * 4)));
  CHECK_THAT(read_error(tmp / "uint32.nrrd"), Contains("unsupported voxel type"));
  write_file(tmp / "int8.mha", cat(mha_header("MET_CHAR", false, "LOCAL"), head(zeros, kCount)));
  CHECK_THAT(read_error(tmp / "int8.mha"), Contains("unsupported voxel type char"));
  Bytes nii_int64 = nifti_header(1024, 64, {kNx, kNy, kNz}, {1, 1, 1});
  nii_int64.insert(nii_int64.end(), zeros.begin(), zeros.end());
  write_file(tmp / "int64.nii", nii_int64);
  CHECK_THAT(read_error(tmp / "int64.nii"), Contains("unsupported voxel type"));

  // Vector voxels: a NRRD with a 3-vector axis first.
  write_file(tmp / "rgb.nrrd",
             cat("NRRD0004\ntype: uchar\ndimension: 4\nsizes: 3 5 4 3\nkinds: vector domain domain domain\n"
                 "encoding: raw\n\n",
                 head(zeros, kCount * 3)));
  CHECK_THAT(read_error(tmp / "rgb.nrrd"), Contains("components"));
  // A real 4-D series.
  write_file(tmp / "series.nrrd", cat(nrrd_header("uchar", "little", "raw", "5 4 3 2", "1 1 1 1"),
                                      head(zeros, kCount * 2)));
  CHECK_THAT(read_error(tmp / "series.nrrd"), Contains("expected a 3-D volume"));
  // 1-D.
  write_file(tmp / "line.nrrd", cat(nrrd_header("uchar", "little", "raw", "60", "1"), head(zeros, kCount)));
  CHECK_THAT(read_error(tmp / "line.nrrd"), Contains("expected a 3-D volume"));
}

TEST_CASE("absurd dims and bad spacing are refused before reading data", "[volume_io][errors]") {
  TempDir tmp("fwvr_volume_io", "absurd");
  const Bytes le = int16_data(false);
  // The header claims far more data than the file has; refused on the header.
  write_file(tmp / "huge.nrrd", cat(nrrd_header("short", "little", "raw", "100000 100000 100000"), le));
  CHECK_THAT(read_error(tmp / "huge.nrrd"), Contains("absurd dims"));
  write_file(tmp / "cube.mha", cat(mha_header("MET_SHORT", false, "LOCAL", "4096 4096 4096"), le));
  CHECK_THAT(read_error(tmp / "cube.mha"), Contains("absurd dims"));
  Bytes nii = nifti_header(4, 16, {30000, 30000, 2}, {1, 1, 1});
  nii.insert(nii.end(), le.begin(), le.end());
  write_file(tmp / "huge.nii", nii);
  CHECK_THAT(read_error(tmp / "huge.nii"), Contains("absurd dims"));

  Bytes zero_pixdim = nifti_header(4, 16, {kNx, kNy, kNz}, {1, 0, 1});
  zero_pixdim.insert(zero_pixdim.end(), le.begin(), le.end());
  write_file(tmp / "zero.nii", zero_pixdim);
  CHECK_THAT(read_error(tmp / "zero.nii"), Contains("spacing"));
  write_file(tmp / "zero.mha", cat(mha_header("MET_SHORT", false, "LOCAL", "5 4 3", "1 0 1"), le));
  CHECK_THAT(read_error(tmp / "zero.mha"), Contains("spacing"));
  // A negative spacing is a flipped axis; orientation is not applied, so it
  // loads with the magnitude (and the voxel order of the file).
  write_file(tmp / "neg.nrrd", cat(nrrd_header("short", "little", "raw", "5 4 3", "1 -2 1"), le));
  CHECK(read_volume(tmp / "neg.nrrd").spacing == std::array<double, 3>{1, 2, 1});
  write_file(tmp / "nan.nrrd", cat(nrrd_header("short", "little", "raw", "5 4 3", "1 nan 1"), le));
  // NRRD: "nan" or no spacing means unknown; ITK reports 1 (kept, see header).
  CHECK(read_volume(tmp / "nan.nrrd").spacing == std::array<double, 3>{1, 1, 1});
}

#if FWVR_HAVE_DATA
// Reference statistics were computed independently of ITK with python3
// (gzip + array, see the report / docs): decompress, skip the 352-byte NIfTI
// header, byte-swap the CT's big-endian int16, then min, max and the exact
// integer sum of all voxels, and a few voxels by index i + Nx (j + Ny k).
// The float sum is accumulated in double; every voxel is an integer below
// 2^12, so the double sum is exact.
namespace {
struct Stats {
  float min, max;
  double sum;
};
Stats stats_of(const Volume& v) {
  Stats s{v.data[0], v.data[0], 0.0};
  for (float x : v.data) {
    s.min = std::min(s.min, x);
    s.max = std::max(s.max, x);
    s.sum += x;
  }
  return s;
}
}  // namespace

TEST_CASE("CT head: 256x256x113 int16 big-endian, spacing 1,1,2", "[volume_io][data]") {
  const Volume v = read_volume(std::string(FWVR_DATA_DIR) + "/cthead_stanford/CThead.nhdr");
  CHECK(v.dims == std::array<int, 3>{256, 256, 113});
  CHECK(v.spacing == std::array<double, 3>{1, 1, 2});
  const Stats s = stats_of(v);
  CHECK(s.min == 0.f);
  CHECK(s.max == 3272.f);
  CHECK(s.sum == 2810724494.0);
  CHECK(v.at(128, 128, 56) == 2322.f);
  CHECK(v.at(100, 60, 10) == 22.f);
  CHECK(v.at(200, 150, 100) == 35.f);
}

TEST_CASE("chris_t1 MR: 188x256x190 uint8, spacing 0.88", "[volume_io][data]") {
  const Volume v = read_volume(std::string(FWVR_DATA_DIR) + "/chris_t1_mr/chris_t1.nii.gz");
  CHECK(v.dims == std::array<int, 3>{188, 256, 190});
  for (double s : v.spacing) CHECK(s == Approx(0.88).epsilon(1e-6));  // pixdim is float32
  const Stats s = stats_of(v);
  CHECK(s.min == 0.f);
  CHECK(s.max == 255.f);
  CHECK(s.sum == 411030734.0);
  CHECK(v.at(94, 128, 95) == 83.f);
  CHECK(v.at(50, 100, 150) == 105.f);
}

TEST_CASE("iguana CT: 210x256x179 uint8, spacing 0.1018", "[volume_io][data]") {
  const Volume v = read_volume(std::string(FWVR_DATA_DIR) + "/iguana_ct/Iguana.nii.gz");
  CHECK(v.dims == std::array<int, 3>{210, 256, 179});
  for (double s : v.spacing) CHECK(s == Approx(0.1018).epsilon(1e-6));
  const Stats s = stats_of(v);
  CHECK(s.min == 0.f);
  CHECK(s.max == 229.f);
  CHECK(s.sum == 317230873.0);
  CHECK(v.at(105, 128, 89) == 80.f);
  CHECK(v.at(60, 200, 30) == 0.f);
}
#endif
