#include "server/spectrum_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>
#include <type_traits>

#include "common/error.h"
#include "server/interpolation_kernel.h"

namespace fwvr {
namespace {

constexpr char kMagic[8] = {'F', 'W', 'V', 'R', 'S', 'P', 'E', 'C'};
constexpr uint32_t kByteOrderMark = 0x01020304;
// 2: the header holds the storage error the build measured
// (Spectrum::storage_error), so a mapped two-byte spectrum is checked against
// a tolerance as a built one is. 3: rows of StoredSpectrum::row_length
// (8 ghost columns before kx = 0, rows of 4k elements: the FFT's own array
// is the float store). An older file is refused (and, its key hashing the
// version, not even looked up): the cache builds it again.
constexpr uint32_t kVersion = 3;
constexpr size_t kHeaderBytes = 4096;

// The header as it is on disk (trivially copyable, no implicit padding:
// every member is 8-byte aligned or grouped in pairs of 4).
struct FileHeader {
  char magic[8];
  uint32_t byte_order;
  uint32_t version;
  uint64_t source_key;
  int32_t dims[3];
  int32_t storage;
  double spacing[3];
  double pad;
  int32_t kernel_type;
  int32_t kernel_width;
  int32_t kernel_premultiply;
  int32_t row_len;
  double kernel_oversampling;  // as built (resolved)
  float scale, offset;
  uint64_t value_bytes;
  uint64_t value_hash;
  double storage_error;  // Spectrum::storage_error of the build (0 for float32)
};
static_assert(std::is_trivially_copyable_v<FileHeader> && sizeof(FileHeader) <= kHeaderBytes);

// 64-bit hash of a byte range: four interleaved lanes of
// h = (h ^ word) * K (K the golden-ratio constant), each then mixed
// (xor-shift-multiply, as splitmix64's finaliser), tail bytes last. Four
// lanes so that the multiplies overlap: ~1 ns per 32 bytes, which keeps the
// check of a GB-sized file well under a second.
class Hash64 {
 public:
  void add(const void* data, size_t bytes) {
    const auto* p = static_cast<const unsigned char*>(data);
    size_t i = 0;
    for (; i + 32 <= bytes; i += 32) {
      uint64_t w[4];
      std::memcpy(w, p + i, 32);
      for (int l = 0; l < 4; ++l) lane_[l] = (lane_[l] ^ w[l]) * kK;
    }
    for (; i < bytes; ++i) tail_ = (tail_ ^ p[i]) * kK;
    length_ += bytes;
  }
  template <class T>
  void add_value(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    add(&v, sizeof v);
  }
  uint64_t value() const {
    uint64_t h = length_;
    for (uint64_t l : lane_) h = mix(h ^ mix(l));
    return mix(h ^ tail_);
  }

 private:
  static constexpr uint64_t kK = 0x9E3779B97F4A7C15ull;
  static uint64_t mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint64_t lane_[4] = {1, 2, 3, 4};
  uint64_t tail_ = 5;
  uint64_t length_ = 0;
};

std::string errno_text() { return std::strerror(errno); }

// A read-only mapping of a whole file, unmapped with the last owner.
struct Mapping {
  void* base = MAP_FAILED;
  size_t bytes = 0;
  ~Mapping() {
    if (base != MAP_FAILED) ::munmap(base, bytes);
  }
};

// An open descriptor, closed on every path.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

uint64_t spectrum_source_key(const Volume& volume, const SpectrumOptions& options) {
  Hash64 h;
  h.add(kMagic, sizeof kMagic);
  h.add_value(kVersion);
  h.add(volume.dims.data(), sizeof volume.dims);
  h.add(volume.spacing.data(), sizeof volume.spacing);
  h.add_value(options.pad);
  h.add_value(static_cast<int32_t>(options.storage));
  h.add_value(static_cast<int32_t>(options.kernel.type));
  h.add_value(static_cast<int32_t>(options.kernel.width));
  h.add_value(static_cast<int32_t>(options.kernel.premultiply));
  h.add_value(options.kernel.oversampling);
  h.add(volume.data.data(), volume.data.size() * sizeof(float));
  return h.value();
}

void save_spectrum(const Spectrum& spectrum, uint64_t source_key, const std::string& path) {
  const StoredSpectrum& stored = spectrum.stored();
  const SpectrumOptions& o = spectrum.options();
  FileHeader hd{};
  std::memcpy(hd.magic, kMagic, sizeof kMagic);
  hd.byte_order = kByteOrderMark;
  hd.version = kVersion;
  hd.source_key = source_key;
  for (int a = 0; a < 3; ++a) {
    hd.dims[a] = spectrum.volume_dims()[a];
    hd.spacing[a] = spectrum.spacing()[a];
  }
  hd.storage = static_cast<int32_t>(o.storage);
  hd.pad = o.pad;
  hd.kernel_type = static_cast<int32_t>(o.kernel.type);
  hd.kernel_width = o.kernel.width;
  hd.kernel_premultiply = o.kernel.premultiply ? 1 : 0;
  hd.kernel_oversampling = o.kernel.oversampling;
  hd.row_len = stored.row_len();
  hd.scale = stored.scale();
  hd.offset = stored.offset();
  hd.value_bytes = stored.value_bytes();
  hd.storage_error = spectrum.storage_error();
  Hash64 h;
  h.add(stored.values(), stored.value_bytes());
  hd.value_hash = h.value();

  std::vector<char> header(kHeaderBytes, 0);
  std::memcpy(header.data(), &hd, sizeof hd);
  const std::filesystem::path target(path);
  const std::string tmp = (target.parent_path() / ("." + target.filename().string() + ".tmp." +
                                                   std::to_string(::getpid())))
                              .string();
  {
    Fd f{::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644)};
    require(f.fd >= 0, "spectrum file " + tmp + ": cannot create it: " + errno_text());
    auto write_all = [&](const void* data, size_t bytes) {
      const char* p = static_cast<const char*>(data);
      while (bytes > 0) {
        const ssize_t n = ::write(f.fd, p, std::min<size_t>(bytes, size_t{1} << 30));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
          const std::string why = n < 0 ? errno_text() : std::string("no progress");
          ::unlink(tmp.c_str());
          throw Error("spectrum file " + tmp + ": write failed: " + why);
        }
        p += n;
        bytes -= static_cast<size_t>(n);
      }
    };
    write_all(header.data(), header.size());
    write_all(stored.values(), stored.value_bytes());
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    throw Error("spectrum file " + path + ": cannot rename " + tmp + " to it: " + why);
  }
}

Spectrum map_spectrum(const std::string& path, uint64_t source_key) {
  const std::string what = "spectrum file " + path + ": ";
  Fd f{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
  require(f.fd >= 0, what + "cannot open it: " + errno_text());
  struct stat st{};
  require(::fstat(f.fd, &st) == 0, what + "cannot stat it: " + errno_text());
  require(S_ISREG(st.st_mode), what + "not a regular file");
  const size_t size = static_cast<size_t>(st.st_size);
  require(size >= kHeaderBytes, what + "shorter than its header (" + std::to_string(size) + " bytes)");

  FileHeader hd{};
  require(::pread(f.fd, &hd, sizeof hd, 0) == static_cast<ssize_t>(sizeof hd), what + "cannot read its header");
  require(std::memcmp(hd.magic, kMagic, sizeof kMagic) == 0, what + "not a fwvr spectrum file");
  require(hd.byte_order == kByteOrderMark, what + "written on a host of the other byte order");
  require(hd.version == kVersion, what + "format version " + std::to_string(hd.version) + ", this build reads " +
                                      std::to_string(kVersion));
  require(hd.source_key == source_key, what + "built from another volume or other options (key mismatch)");
  require(hd.value_bytes == size - kHeaderBytes,
          what + "holds " + std::to_string(size - kHeaderBytes) + " value bytes, its header says " +
              std::to_string(hd.value_bytes) + " (truncated or appended to)");
  require(hd.storage >= 0 && hd.storage <= static_cast<int32_t>(SpectrumStorage::kHalf),
          what + "unknown storage " + std::to_string(hd.storage));
  require(hd.kernel_type >= 0 && hd.kernel_type <= static_cast<int32_t>(KernelType::kExpSemicircle),
          what + "unknown kernel type " + std::to_string(hd.kernel_type));
  // A relative rms error: finite, in [0, 1] (the value hash does not cover the header).
  require(std::isfinite(hd.storage_error) && hd.storage_error >= 0 && hd.storage_error <= 1,
          what + "bad storage error in its header");

  SpectrumOptions o;
  o.pad = hd.pad;
  o.storage = static_cast<SpectrumStorage>(hd.storage);
  o.kernel.type = static_cast<KernelType>(hd.kernel_type);
  o.kernel.width = hd.kernel_width;
  o.kernel.premultiply = hd.kernel_premultiply != 0;
  o.kernel.oversampling = hd.kernel_oversampling;
  const std::array<int, 3> dims{hd.dims[0], hd.dims[1], hd.dims[2]};
  const std::array<double, 3> spacing{hd.spacing[0], hd.spacing[1], hd.spacing[2]};

  auto map = std::make_shared<Mapping>();
  map->base = ::mmap(nullptr, size, PROT_READ, MAP_SHARED, f.fd, 0);
  require(map->base != MAP_FAILED, what + "cannot map it: " + errno_text());
  map->bytes = size;
  const void* values = static_cast<const char*>(map->base) + kHeaderBytes;
  ::madvise(map->base, size, MADV_SEQUENTIAL);  // the hash reads it once in order (advice only)
  Hash64 h;
  h.add(values, hd.value_bytes);
  ::madvise(map->base, size, MADV_NORMAL);  // views gather at random
  require(h.value() == hd.value_hash, what + "its values do not match their hash (damaged)");

  // Dims, spacing, pad, kernel, scale and the value count against the
  // padded size: the checks of a build, in Spectrum::from_stored.
  try {
    return Spectrum::from_stored(dims, spacing, o, hd.scale, hd.offset, std::shared_ptr<const void>(map, values),
                                 values, hd.value_bytes, hd.storage_error);
  } catch (const Error& e) {
    throw Error(what + e.what());
  }
}

Spectrum cached_spectrum(const Volume& volume, const SpectrumOptions& options, const std::string& dir,
                         const std::function<void(const std::string&)>& log, SpectrumSource* source) {
  auto say = [&](const std::string& line) {
    if (log) log(line);
  };
  const uint64_t key = spectrum_source_key(volume, options);
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(key));
  const std::string path = (std::filesystem::path(dir) / (std::string(hex) + ".fwspec")).string();
  std::error_code ec;
  if (std::filesystem::exists(path, ec)) {
    try {
      Spectrum s = map_spectrum(path, key);
      if (source) *source = SpectrumSource::kMapped;
      return s;
    } catch (const Error& e) {
      say(std::string(e.what()) + "; building the spectrum again");
    }
  }
  Spectrum built = Spectrum::build(volume, options);
  if (source) *source = SpectrumSource::kBuilt;
  try {
    std::filesystem::create_directories(dir, ec);
    save_spectrum(built, key, path);
    Spectrum mapped = map_spectrum(path, key);  // the page cache's copy, shared with other replicas
    if (source) *source = SpectrumSource::kSaved;
    return mapped;
  } catch (const Error& e) {
    say(std::string(e.what()) + "; serving the spectrum from memory");
  }
  return built;
}

}  // namespace fwvr
