// Orientation as ITK and 3D Slicer see it (patient LPS from the header's
// direction matrix), and the load checks of issue #11 items 6 and 7:
// declared sizes against the data before any large allocation, non-finite
// voxels refused with their count, int32 and float64 voxels accepted.
//
// Images: a random 24^3 volume (energy at every frequency, so a wrong
// mapping cannot hide) written with headers that differ only in the
// direction matrix, rendered by render_offline from the front (the default
// view: d = +y, up = +z, so screen right = +x, the patient's left) with
// es6 @ 20 % and the fit (s = 1). A direction's sign flips the grid about
// its centre, so the image is the mirror about the image centre: pixel c
// <-> (M - c) mod M (voxel centres at i - N/2, pixel centres at c - M/2, M = N
// even). A 90 degree rotation about the viewing axis rotates the image:
// B(c, r) = A((M - r) mod M, c) (derivation in the test). The two renders
// sample the spectrum at different points, so they agree to the kernel's
// interpolation error (es6 @ 20 %: ~1e-4 of the range); the bound 2e-3 is
// far below the 0.1-0.3 NRMSE between unrelated images, checked each time.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>

#include "render/image_metrics.h"
#include "server/memory.h"
#include "server/volume_io.h"
#include "render/offline_render.h"

using namespace fwvr;
using Catch::Matchers::Contains;
using fwvr::testing::Bytes;
using fwvr::testing::error_of;
using fwvr::testing::TempDir;
using fwvr::testing::write_file;

namespace {

constexpr int kN = 24;

const Volume& test_volume() {
  static const Volume v = fwvr::testing::random_volume({kN, kN, kN}, {1, 1, 1}, 7);
  return v;
}

Bytes float_bytes(const std::vector<float>& data) {
  Bytes b(data.size() * 4);
  std::memcpy(b.data(), data.data(), b.size());
  return b;
}

Bytes cat(const std::string& text, const Bytes& data) {
  Bytes b(text.begin(), text.end());
  b.insert(b.end(), data.begin(), data.end());
  return b;
}

// Columns of the direction matrix: the patient (LPS) direction of grid axes 0, 1, 2.
using Axes = std::array<std::array<int, 3>, 3>;
const Axes kIdentity{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
const Axes kFlipX{{{-1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
// Rotation by 90 degrees about +y: grid x -> patient +z, grid z -> patient -x.
const Axes kRotY{{{0, 0, 1}, {0, 1, 0}, {-1, 0, 0}}};

std::string vec(const std::array<int, 3>& a) {
  return "(" + std::to_string(a[0]) + "," + std::to_string(a[1]) + "," + std::to_string(a[2]) + ")";
}

void write_nrrd(const std::string& path, const Axes& axes) {
  const std::string h = "NRRD0004\ntype: float\ndimension: 3\nsizes: 24 24 24\nspace: left-posterior-superior\n"
                        "space directions: " +
                        vec(axes[0]) + " " + vec(axes[1]) + " " + vec(axes[2]) +
                        "\nspace origin: (0,0,0)\nendian: little\nencoding: raw\n\n";
  write_file(path, cat(h, float_bytes(test_volume().data)));
}

// MetaImage: TransformMatrix lists the direction row by row of ITK's matrix
// transposed, i.e. axis 0's direction first (MetaIO's convention).
void write_mha(const std::string& path, const Axes& axes) {
  std::string m;
  for (const auto& a : axes)
    for (int v : a) m += std::to_string(v) + " ";
  const std::string h = "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
                        "CompressedData = False\nTransformMatrix = " +
                        m + "\nOffset = 0 0 0\nDimSize = 24 24 24\nElementSpacing = 1 1 1\n"
                            "ElementType = MET_FLOAT\nElementDataFile = LOCAL\n";
  write_file(path, cat(h, float_bytes(test_volume().data)));
}

// NIfTI-1 with an sform (code 1, scanner anatomical) and no qform. NIfTI's
// world is RAS: the LPS directions with the first two components negated.
void write_nifti(const std::string& path, const Axes& axes) {
  Bytes h(352, 0);
  auto put = [&](std::size_t off, const auto& v) { std::memcpy(h.data() + off, &v, sizeof(v)); };
  put(0, std::int32_t{348});
  const std::int16_t dim[8] = {3, kN, kN, kN, 1, 1, 1, 1};
  put(40, dim);
  put(70, std::int16_t{16});  // float32
  put(72, std::int16_t{32});
  const float pd[8] = {1.f, 1.f, 1.f, 1.f, 0, 0, 0, 0};
  put(76, pd);
  put(108, 352.f);
  h[123] = 2;
  put(252, std::int16_t{0});
  put(254, std::int16_t{1});
  for (int r = 0; r < 3; ++r) {
    const float sign = r < 2 ? -1.f : 1.f;
    const float row[4] = {sign * axes[0][r], sign * axes[1][r], sign * axes[2][r], 0.f};
    put(280 + 16 * r, row);
  }
  std::memcpy(h.data() + 344, "n+1\0", 4);
  write_file(path, cat(std::string(h.begin(), h.end()), float_bytes(test_volume().data)));
}

Image front(const std::string& path) {
  RenderOptions o;
  o.volume_path = path;
  o.spectrum.kernel = parse_kernel("es6");
  o.spectrum.threads = 2;
  return render_offline(o).image;
}

Image mirrored(const Image& a) {
  Image b = a;
  const int m = a.width;
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) b.at(c, r) = a.at((m - c) % m, r);
  return b;
}

// B(c, r) = A((M - r) mod M, c): with u = +x and v = -z in the patient
// frame, kRotY maps them into the grid as u' = D^T u = -z_grid and
// v' = D^T (-z) = -x_grid, so B's pixel (a right, b down) shows grid
// (x, z) = (-b, -a), which A shows at (right, down) = (x, -z) = (-b, a).
Image rotated(const Image& a) {
  Image b = a;
  const int m = a.width;
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) b.at(c, r) = a.at((m - r) % m, c);
  return b;
}

void check_format(void (*writer)(const std::string&, const Axes&), const std::string& ext) {
  TempDir tmp("fwvr_orientation", ext);
  writer(tmp / ("id." + ext), kIdentity);
  writer(tmp / ("flip." + ext), kFlipX);
  writer(tmp / ("rot." + ext), kRotY);
  const Volume v = read_volume(tmp / ("flip." + ext));
  CHECK(v.direction[0] == Approx(-1));
  const Volume w = read_volume(tmp / ("rot." + ext));
  CHECK(w.direction[6] == Approx(1));   // row z, column 0: grid x -> +z
  CHECK(w.direction[2] == Approx(-1));  // row x, column 2: grid z -> -x
  const Image a = front(tmp / ("id." + ext)), f = front(tmp / ("flip." + ext)),
              r = front(tmp / ("rot." + ext));
  REQUIRE(a.width == kN);
  CHECK(nrmse(f, mirrored(a)) < 2e-3);
  CHECK(nrmse(f, a) > 0.05);
  CHECK(nrmse(r, rotated(a)) < 2e-3);
  CHECK(nrmse(r, a) > 0.05);
  CHECK(nrmse(r, mirrored(a)) > 0.05);
}

}  // namespace

TEST_CASE("NRRD: a flipped direction mirrors the image, a rotated one rotates it", "[volume_io][orientation]") {
  check_format(write_nrrd, "nrrd");
}

TEST_CASE("NIfTI sform: a flipped direction mirrors the image, a rotated one rotates it",
          "[volume_io][orientation]") {
  check_format(write_nifti, "nii");
}

TEST_CASE("MetaImage TransformMatrix: a flipped direction mirrors the image, a rotated one rotates it",
          "[volume_io][orientation]") {
  check_format(write_mha, "mha");
}

TEST_CASE("a sheared direction matrix is refused", "[volume_io][orientation][errors]") {
  TempDir tmp("fwvr_orientation", "shear");
  const std::string h = "NRRD0004\ntype: float\ndimension: 3\nsizes: 24 24 24\nspace: left-posterior-superior\n"
                        "space directions: (1,0,0) (0.5,1,0) (0,0,1)\nendian: little\nencoding: raw\n\n";
  write_file(tmp / "shear.nrrd", cat(h, float_bytes(test_volume().data)));
  CHECK_THAT(error_of([&] { read_volume(tmp / "shear.nrrd"); }), Contains("not orthonormal"));
}

TEST_CASE("int32 and float64 voxels are read", "[volume_io]") {
  TempDir tmp("fwvr_orientation", "types");
  const int n = 4 * 3 * 2;
  Bytes i32(n * 4), f64(n * 8);
  for (int i = 0; i < n; ++i) {
    const std::int32_t a = i * 100000 - 1000000;
    const double b = i * 0.25 - 2.0;
    std::memcpy(i32.data() + 4 * i, &a, 4);
    std::memcpy(f64.data() + 8 * i, &b, 8);
  }
  const std::string h = "NRRD0004\ndimension: 3\nsizes: 4 3 2\nendian: little\nencoding: raw\ntype: ";
  write_file(tmp / "i32.nrrd", cat(h + "int\n\n", i32));
  write_file(tmp / "f64.nrrd", cat(h + "double\n\n", f64));
  const Volume a = read_volume(tmp / "i32.nrrd"), b = read_volume(tmp / "f64.nrrd");
  for (int i = 0; i < n; ++i) {
    CHECK(a.data[i] == static_cast<float>(i * 100000 - 1000000));
    CHECK(b.data[i] == static_cast<float>(i * 0.25 - 2.0));
  }
  RawVolumeSpec spec = parse_raw_spec("4x3x2", "float64");
  write_file(tmp / "f64.raw", f64);
  CHECK(read_raw_volume(tmp / "f64.raw", spec).data[5] == static_cast<float>(5 * 0.25 - 2.0));
}

TEST_CASE("non-finite voxels are refused with their count", "[volume_io][errors]") {
  TempDir tmp("fwvr_orientation", "nan");
  std::vector<float> data(test_volume().data);
  data[10] = std::numeric_limits<float>::quiet_NaN();
  data[20] = std::numeric_limits<float>::infinity();
  data[30] = -std::numeric_limits<float>::infinity();
  const std::string h = "NRRD0004\ntype: float\ndimension: 3\nsizes: 24 24 24\nendian: little\nencoding: raw\n\n";
  write_file(tmp / "nan.nrrd", cat(h, float_bytes(data)));
  const std::string msg = error_of([&] { read_volume(tmp / "nan.nrrd"); });
  CHECK_THAT(msg, Contains("3 non-finite voxels"));
  CHECK_THAT(msg, Contains("index 10"));
  // A float64 beyond float range is infinite once converted: refused too.
  Bytes big(24 * 8, 0);
  const double huge = 1e300;
  std::memcpy(big.data() + 8, &huge, 8);
  write_file(tmp / "big.raw", big);
  CHECK_THAT(error_of([&] { read_raw_volume(tmp / "big.raw", parse_raw_spec("4x3x2", "float64")); }),
             Contains("1 non-finite voxel "));
}

TEST_CASE("a header declaring 1024^3 over a few bytes fails before allocating", "[volume_io][errors]") {
  // The declared payload (1 GiB of uint8, 4 GiB of float) against a 38-byte
  // gzip stream and a 100-byte raw file: refused from the header and the
  // stream's length, with RSS growing by far less than the declared size
  // (bound 64 MiB: the inflate buffers and ITK's objects are a few MiB).
  TempDir tmp("fwvr_orientation", "bomb");
  const std::string small = "tiny";
  Bytes gz;
  {
    z_stream zs{};
    REQUIRE(deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) == Z_OK);
    gz.resize(128);
    zs.next_in = reinterpret_cast<unsigned char*>(const_cast<char*>(small.data()));
    zs.avail_in = static_cast<uInt>(small.size());
    zs.next_out = gz.data();
    zs.avail_out = static_cast<uInt>(gz.size());
    REQUIRE(deflate(&zs, Z_FINISH) == Z_STREAM_END);
    gz.resize(zs.total_out);
    deflateEnd(&zs);
  }
  write_file(tmp / "bomb.raw.gz", gz);
  write_file(tmp / "bomb.nhdr", cat("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1024 1024 1024\n"
                                    "encoding: gzip\ndata file: bomb.raw.gz\n",
                                    {}));
  write_file(tmp / "bombf.nhdr", cat("NRRD0004\ntype: float\ndimension: 3\nsizes: 1024 1024 1024\n"
                                     "endian: little\nencoding: gzip\ndata file: bomb.raw.gz\n",
                                     {}));
  write_file(tmp / "bomb.nrrd", cat("NRRD0004\ntype: float\ndimension: 3\nsizes: 1024 1024 1024\n"
                                    "endian: little\nencoding: raw\n\n",
                                    Bytes(100, 0)));
  const size_t before = current_rss_bytes();
  for (const char* name : {"bomb.nhdr", "bombf.nhdr", "bomb.nrrd"}) {
    INFO(name);
    const std::string msg = error_of([&] { read_volume(tmp / name); });
    CHECK_THAT(msg, Contains("truncated voxel data"));
    CHECK(current_rss_bytes() < before + (64u << 20));
  }
}
