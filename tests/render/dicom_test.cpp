// CT as scanners export it: a DICOM series written here (ITK's GDCM IO,
// one file per slice, file names shuffled so that their order is not the
// slices' order), HU with RescaleIntercept -1000 (ITK's writer takes the
// HU and stores HU + 1000, the inverse rescale; the reader must add -1000),
// coronal slices in LPS (ImageOrientationPatient row (1,0,0), column
// (0,0,-1), so the slice normal is +y and ImagePositionPatient steps along
// +y), read as a folder and rendered; the same HU as NRRD with the same
// space directions must give the same image: with --hu on for the NRRD
// (the DICOM CT is converted by default, the NRRD has no modality), and with
// the conversion off on both. Equality to float rounding: both spectra are
// built from identical volumes, so the bound 1e-6 (NRMSE) is rounding; a
// mirrored or unconverted image is checked to be far off.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>

#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkImageFileWriter.h>
#include <itkMetaDataObject.h>

#include "render/image_metrics.h"
#include "render/offline_render.h"
#include "server/volume_io.h"

using namespace fwvr;
using Catch::Matchers::Contains;
using fwvr::testing::error_of;
using fwvr::testing::TempDir;
using fwvr::testing::write_file;

namespace {

constexpr int kNx = 20, kNy = 16, kNz = 12;  // columns, rows, slices
constexpr double kPixel = 0.8, kSlice = 1.5;

// HU: air outside an off-centre ellipsoid of soft tissue and bone.
int hu_at(int i, int j, int k) {
  const double x = (i - 8.0) / 7, y = (j - 9.0) / 5.5, z = (k - 5.0) / 4.5;
  const double r = x * x + y * y + z * z;
  if (r > 1) return -1000;
  return r < 0.3 ? 1200 : 40 + 10 * ((i + 2 * j + 3 * k) % 7);
}

void write_series(const std::string& dir) {
  using Slice = itk::Image<std::int16_t, 3>;
  std::vector<int> order(kNz);
  for (int k = 0; k < kNz; ++k) order[k] = k;
  std::shuffle(order.begin(), order.end(), std::mt19937(5));
  for (int k = 0; k < kNz; ++k) {
    auto slice = Slice::New();
    Slice::RegionType region;
    region.SetSize({{kNx, kNy, 1}});
    slice->SetRegions(region);
    slice->Allocate();
    for (int j = 0; j < kNy; ++j)
      for (int i = 0; i < kNx; ++i)
        slice->SetPixel({{i, j, 0}}, static_cast<std::int16_t>(hu_at(i, j, k)));
    Slice::SpacingType sp;
    sp[0] = kPixel, sp[1] = kPixel, sp[2] = kSlice;
    slice->SetSpacing(sp);
    Slice::PointType origin;
    origin[0] = -7.5, origin[1] = 3.0 + k * kSlice, origin[2] = 12.0;
    slice->SetOrigin(origin);
    Slice::DirectionType d;
    d.Fill(0);
    d[0][0] = 1;   // row direction (1,0,0)
    d[2][1] = -1;  // column direction (0,0,-1)
    d[1][2] = 1;   // normal (0,1,0)
    slice->SetDirection(d);
    auto io = itk::GDCMImageIO::New();
    io->KeepOriginalUIDOn();
    itk::MetaDataDictionary& dict = slice->GetMetaDataDictionary();  // the writer copies the image's
    itk::EncapsulateMetaData<std::string>(dict, "0008|0060", "CT");
    itk::EncapsulateMetaData<std::string>(dict, "0020|000d", "1.2.826.0.1.3680043.2.1125.1");
    itk::EncapsulateMetaData<std::string>(dict, "0020|000e", "1.2.826.0.1.3680043.2.1125.1.2");
    itk::EncapsulateMetaData<std::string>(dict, "0008|0018",
                                          "1.2.826.0.1.3680043.2.1125.1.2." + std::to_string(k + 1));
    itk::EncapsulateMetaData<std::string>(dict, "0020|0013", std::to_string(k + 1));
    itk::EncapsulateMetaData<std::string>(dict, "0028|1052", "-1000");
    itk::EncapsulateMetaData<std::string>(dict, "0028|1053", "1");
    auto writer = itk::ImageFileWriter<Slice>::New();
    writer->SetImageIO(io);
    writer->SetInput(slice);
    writer->SetFileName(dir + "/img" + std::to_string(order[k] * 37 % 101) + ".dcm");
    writer->Update();
  }
}

// The same HU as a float NRRD with the series' geometry: grid axes (1,0,0),
// (0,0,-1), (0,1,0) in LPS.
void write_nrrd(const std::string& path) {
  std::string h = "NRRD0004\ntype: float\ndimension: 3\nsizes: 20 16 12\nspace: left-posterior-superior\n"
                  "space directions: (0.8,0,0) (0,0,-0.8) (0,1.5,0)\nspace origin: (-7.5,3,12)\n"
                  "endian: little\nencoding: raw\n\n";
  fwvr::testing::Bytes b(h.begin(), h.end());
  for (int k = 0; k < kNz; ++k)
    for (int j = 0; j < kNy; ++j)
      for (int i = 0; i < kNx; ++i) {
        const float v = static_cast<float>(hu_at(i, j, k));
        const auto* p = reinterpret_cast<const unsigned char*>(&v);
        b.insert(b.end(), p, p + 4);
      }
  write_file(path, b);
}

Image render(const std::string& path, HuMode hu, Vec3 direction = {0, 1, 0}) {
  RenderOptions o;
  o.volume_path = path;
  o.hu = hu;
  o.direction = direction;
  o.spectrum.kernel = parse_kernel("es6");
  o.spectrum.threads = 2;
  return render_offline(o).image;
}

}  // namespace

TEST_CASE("a DICOM CT series renders like the same HU as NRRD, converted to attenuation", "[volume_io][dicom]") {
  TempDir tmp("fwvr_dicom", "series");
  const std::string series = tmp / "series";
  std::filesystem::create_directories(series);
  write_series(series);
  write_nrrd(tmp / "same.nrrd");

  const Volume v = read_volume(series);
  REQUIRE(v.dims == std::array<int, 3>{kNx, kNy, kNz});
  CHECK(v.modality == "CT");
  CHECK(v.spacing[0] == Approx(kPixel));
  CHECK(v.spacing[2] == Approx(kSlice));
  CHECK(v.direction[3 * 2 + 1] == Approx(-1));  // column direction -z
  CHECK(v.direction[3 * 1 + 2] == Approx(1));   // slices along +y
  // Slices in position order whatever the file names, rescale applied.
  for (int k = 0; k < kNz; ++k)
    for (int j = 0; j < kNy; j += 3)
      for (int i = 0; i < kNx; i += 3) REQUIRE(v.at(i, j, k) == static_cast<float>(hu_at(i, j, k)));

  for (const Vec3 d : {Vec3{0, 1, 0}, Vec3{1, 0.6, -0.3}}) {
    const Image dicom = render(series, HuMode::kAuto, d), nrrd_mu = render(tmp / "same.nrrd", HuMode::kOn, d);
    const Image dicom_hu = render(series, HuMode::kOff, d), nrrd_hu = render(tmp / "same.nrrd", HuMode::kAuto, d);
    CHECK(nrmse(dicom, nrrd_mu) < 1e-6);
    CHECK(nrmse(dicom_hu, nrrd_hu) < 1e-6);
    CHECK(nrmse(nrrd_hu, nrrd_mu) > 0.01);  // the conversion is not the identity up to scale
  }
  // Air is 0 after the conversion: the picture's corners (rays through air only) are dark.
  const Image mu = render(series, HuMode::kAuto);
  CHECK(std::abs(mu.at(0, 0)) < 1e-3 * *std::max_element(mu.pixels.begin(), mu.pixels.end()));
}

TEST_CASE("HU conversion: mu = mu_water (1 + HU / 1000), air clamped to 0", "[volume_io]") {
  Volume v;
  v.dims = {4, 1, 1};
  v.data = {-1024.f, -1000.f, 0.f, 1000.f};
  CHECK_FALSE(hounsfield_to_attenuation(v, HuMode::kAuto));  // no modality: left alone
  CHECK(v.data[0] == -1024.f);
  v.modality = "MR";
  CHECK_FALSE(hounsfield_to_attenuation(v, HuMode::kAuto));
  CHECK(hounsfield_to_attenuation(v, HuMode::kOn, 0.02));
  CHECK(v.data[0] == 0.f);
  CHECK(v.data[1] == 0.f);
  CHECK(v.data[2] == Approx(0.02));
  CHECK(v.data[3] == Approx(0.04));
  CHECK_THAT(error_of([] { parse_hu_mode("yes"); }), Contains("--hu"));
}

TEST_CASE("a folder without a DICOM series is refused", "[volume_io][dicom][errors]") {
  TempDir tmp("fwvr_dicom", "empty");
  write_file(tmp / "notes.txt", {'h', 'i'});
  CHECK_THAT(error_of([&] { read_volume(tmp.dir.string()); }), Contains("DICOM"));
}
