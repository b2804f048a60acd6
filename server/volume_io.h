#pragma once
// Reading volumes from disk into fwvr::Volume (float, x fastest, spacing in
// the file's world units).
//
// read_volume() dispatches on the file extension to one ITK ImageIO:
//   .nrrd (attached header), .nhdr (detached header; raw, gzip, any endianness)
//   .nii, .nii.gz (NIfTI-1)
//   .mha (attached), .mhd (detached data file)
// The IO object is created directly, not through itk::ImageIOFactory, so
// reading does not depend on the static factory registration that
// include(${ITK_USE_FILE}) injects (see docs toolchain pitfall 9), and a file
// with an unknown extension is refused instead of being probed by every
// registered reader.
//
// Accepted content, checked from the header before any voxel is allocated:
// * 3-D, or 2-D read as Nz = 1 with sz = 1; more dimensions only when the
//   extra ones have size 1 (NIfTI files often say dim[0] = 4 with nt = 1);
// * one component per voxel; component type uint8, int16, uint16, int32,
//   float32 or float64, converted to float (anything else is "unsupported
//   voxel type");
// * each size in [1, kMaxVolumeDim] and at most kMaxVolumeVoxels voxels;
// * every spacing finite and non-zero; a negative one (MetaImage
//   ElementSpacing) flips its axis in the direction matrix. A zero spacing is an error, not a silent 1:
//   the spacing sets the aspect of every rendered image, and a guessed value
//   gives a wrong picture that looks right. niftilib would turn pixdim 0 into
//   1 before ITK sees it, so the raw NIfTI header is checked here. NRRD is
//   the exception: a missing or "nan" spacing means "unknown" in that format
//   and ITK reports 1, which we keep (it cannot be told apart).
// * the data is complete. ITK does not report a short NIfTI payload
//   (niftilib zero-fills it) nor a short or corrupt MetaImage block (MetaIO
//   prints to stderr and returns), so both are checked here before reading:
//   NIfTI by vox_offset + voxels x bitpix / 8 against the file size, for
//   .nii.gz by decompressing once to count (65-95 ms of CPU, a third
//   of the load time of the real .nii.gz volumes); MetaImage by its header against the data
//   file's size, compressed blocks by inflating them; NRRD raw and gzip data
//   likewise (check_nrrd_payload), before the voxel buffer is allocated, so
//   a header declaring 1024^3 over a few bytes fails at once;
// * every voxel finite (after conversion to float): NaN or infinite voxels
//   are refused with their count.
// NIfTI: ITK applies scl_slope / scl_inter itself and then reports float32
// voxels; the Volume holds the scaled values. Quirk kept: for scl_slope 0
// (no scaling, says the standard) ITK 5.2 uses slope 1 and still adds
// scl_inter. Big- and little-endian files are read.
// Orientation: Volume::direction and Volume::origin are the patient (LPS)
// frame as ITK reports it and 3D Slicer shows it: NRRD "space directions"
// (normalised; "space" RAS/LPS converted by ITK) and "space origin", NIfTI
// sform (else qform, converted from RAS by ITK), MetaImage TransformMatrix
// and Offset. A direction matrix that is not orthonormal (to 1e-4) is
// refused. Voxel (i, j, k) of the Volume is voxel (i, j, k) of the file's
// grid; views are mapped into that grid (common/geometry.h,
// to_volume_frame). Spacing is taken as ITK reports it (NIfTI
// pixdim[1..3], NRRD the length of each space direction or the "spacings"
// field, MetaImage ElementSpacing).
//
// Every failure, including those ITK reports as itk::ExceptionObject, is a
// fwvr::Error whose message starts with the path.

#include <array>
#include <cstddef>
#include <string>

#include "server/volume.h"

namespace fwvr {

// Largest accepted size along one axis.
inline constexpr int kMaxVolumeDim = 4096;
// Largest accepted voxel count: 2^30 = 1024^3, i.e. 4 GiB as float. The
// frequency-domain preprocessing pads and transforms the volume, so anything
// larger cannot be processed on the machines this runs on; a header that
// claims more is treated as corrupt ("absurd dims").
inline constexpr std::size_t kMaxVolumeVoxels = std::size_t{1} << 30;

// Reads a NRRD, NIfTI-1 or MetaImage volume (see above), or, when `path` is
// a folder, the one DICOM series in it (ITK's GDCM IO: slices ordered by
// ImagePositionPatient, orientation from ImageOrientationPatient, rescale
// slope / intercept applied, Volume::modality from (0008,0060)). Volume::name
// is the file or folder name without its parents.
Volume read_volume(const std::string& path);

// CT numbers to linear attenuation, as plastimatch drr does:
//   mu = mu_water (1 + HU / 1000), clamped to >= 0 (air and below: 0),
// in 1 / world unit (mm) when mu_water is; the projection is then the
// line integral of mu, and exp(-p) the transmission. kAuto converts a
// volume whose modality is "CT" (a DICOM CT series; NRRD, NIfTI and
// MetaImage carry no modality and are left as they are), kOn always, kOff
// never. Returns whether it converted.
enum class HuMode { kAuto, kOn, kOff };
HuMode parse_hu_mode(const std::string& text);  // "auto", "on", "off"
// mu_water = 0.02 / mm: water near 70 keV (0.019-0.021 / mm).
inline constexpr double kMuWaterPerMm = 0.02;
bool hounsfield_to_attenuation(Volume& volume, HuMode mode, double mu_water = kMuWaterPerMm);

// Hand-written on purpose: headerless data has no format for a library to
// parse, only the size check against the file (before allocating) and a swap.
// A headerless raw volume: voxels x fastest, then y, then z, immediately after
// `header_bytes` bytes that are skipped. The file size must be exactly
// header_bytes + Nx Ny Nz * bytes_per_voxel(type).
struct RawVolumeSpec {
  std::array<int, 3> dims{0, 0, 0};  // Nx, Ny, Nz, each in [1, kMaxVolumeDim]
  std::string type;                  // voxel type name, see parse_voxel_type_name()
  bool big_endian = false;           // byte order of multi-byte voxels
  std::array<double, 3> spacing{1, 1, 1};  // world units (mm) per voxel, > 0
  std::size_t header_bytes = 0;      // bytes to skip at the start of the file
};

// Reads a raw volume described by `spec`. Throws fwvr::Error naming the file
// for a missing file, a size other than the expected one, a bad spec.
Volume read_raw_volume(const std::string& path, const RawVolumeSpec& spec);

// Canonical voxel type names: "uint8", "int16", "uint16", "int32", "float32",
// "float64". Also accepted (case-insensitive): u8 uchar, i16 short, u16
// ushort, i32 int, f32 float, f64 double.
// Returns the canonical name; throws fwvr::Error("unsupported voxel type X").
std::string parse_voxel_type_name(const std::string& text);

// Bytes per voxel of a canonical or alias type name.
std::size_t voxel_type_bytes(const std::string& type);

// "256x256x113" (also 'X' or ',' between the numbers) -> {256, 256, 113}.
// Throws fwvr::Error naming `what` (e.g. "--dims").
std::array<int, 3> parse_dims(const std::string& text, const std::string& what = "dims");

// "0.88" (isotropic) or "1,1,2" -> spacing; each finite and > 0.
std::array<double, 3> parse_spacing(const std::string& text, const std::string& what = "spacing");

// Builds a spec from CLI strings: dims "256x256x113", type "int16",
// endian "little" or "big", spacing as parse_spacing(), header byte count.
RawVolumeSpec parse_raw_spec(const std::string& dims, const std::string& type,
                             const std::string& endian = "little",
                             const std::string& spacing = "1",
                             std::size_t header_bytes = 0);

}  // namespace fwvr
