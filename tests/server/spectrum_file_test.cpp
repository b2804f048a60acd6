// Spectrum files (server/spectrum_file.h): a mapped spectrum is the built one
// bit for bit, the cache maps what it saved and rebuilds what it must, and a
// damaged or foreign file is refused with its reason, never served.

#include <catch2/catch.hpp>

#include "tests/support/test_support.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/geometry.h"
#include "server/dataset_registry.h"
#include "server/slice_extractor.h"
#include "server/spectrum_file.h"

using namespace fwvr;
using fwvr::testing::random_volume;
using fwvr::testing::TempDir;

namespace {

SpectrumOptions options_for(SpectrumStorage storage, double pad = 0.2, const std::string& kernel = "es6") {
  SpectrumOptions o;
  o.pad = pad;
  o.kernel = parse_kernel(kernel);
  o.storage = storage;
  o.threads = 2;
  return o;
}

// Every stored element, ghosts included, compared bit for bit.
bool same_values(const Spectrum& a, const Spectrum& b) {
  const StoredSpectrum& x = a.stored();
  const StoredSpectrum& y = b.stored();
  return x.storage() == y.storage() && x.row_len() == y.row_len() && x.scale() == y.scale() &&
         x.offset() == y.offset() && x.value_bytes() == y.value_bytes() &&
         std::memcmp(x.values(), y.values(), x.value_bytes()) == 0;
}

HalfSpectrum view_of(const Spectrum& s) {
  SliceRequest r{make_view_basis({1, 0.35, 0.2}), 32, 1.3, s.options().kernel};
  return extract_slice(s, r, 1);
}

std::vector<char> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::vector<char>& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("a saved and mapped spectrum is the built one, bit for bit, in every storage", "[spectrum_file]") {
  TempDir tmp("fwvr_spectrum_file", "roundtrip");
  const Volume v = random_volume({13, 10, 7}, {1.0, 0.8, 2.0}, 5);
  for (SpectrumStorage storage : {SpectrumStorage::kFloat32, SpectrumStorage::kInt16, SpectrumStorage::kHalf}) {
    INFO(storage_name(storage));
    const SpectrumOptions o = options_for(storage);
    const Spectrum built = Spectrum::build(v, o);
    const uint64_t key = spectrum_source_key(v, o);
    save_spectrum(built, key, tmp / "s.fwspec");
    const Spectrum mapped = map_spectrum(tmp / "s.fwspec", key);
    CHECK(mapped.stored().borrowed());
    CHECK_FALSE(built.stored().borrowed());
    CHECK(same_values(built, mapped));
    CHECK(mapped.padded_dims() == built.padded_dims());
    CHECK(mapped.volume_dims() == built.volume_dims());
    CHECK(mapped.spacing() == built.spacing());
    CHECK(mapped.oversampling() == built.oversampling());
    CHECK(kernel_name(mapped.options().kernel) == kernel_name(built.options().kernel));
    CHECK(mapped.options().kernel.oversampling == built.options().kernel.oversampling);
    // The storage error the build measured travels with the file (format 2):
    // a mapped two-byte spectrum is checked against a tolerance as a built one.
    CHECK(mapped.storage_error() == built.storage_error());
    if (storage == SpectrumStorage::kFloat32) CHECK(built.storage_error() == 0);
    else CHECK(built.storage_error() > 0);
    // A view through the mapped values: the same gather over the same bits.
    const HalfSpectrum a = view_of(built), b = view_of(mapped);
    REQUIRE(a.count() == b.count());
    CHECK(std::memcmp(a.data(), b.data(), a.count() * sizeof(cfloat)) == 0);
    // Negative and wrapped indices go through the same decode.
    CHECK(mapped.at(-3, 11, -2) == built.at(-3, 11, -2));
  }
}

TEST_CASE("the source key changes with every input the values depend on", "[spectrum_file]") {
  const Volume v = random_volume({8, 8, 6}, {1, 1, 1}, 9);
  const SpectrumOptions o = options_for(SpectrumStorage::kFloat32);
  const uint64_t k = spectrum_source_key(v, o);
  CHECK(spectrum_source_key(v, o) == k);
  Volume w = v;
  w.data[17] = std::nextafter(w.data[17], 2.f);  // one voxel, one ulp
  CHECK(spectrum_source_key(w, o) != k);
  w = v;
  w.spacing[2] = 1.5;
  CHECK(spectrum_source_key(w, o) != k);
  w = v;
  w.dims = {8, 6, 8};  // the same voxels in another shape
  CHECK(spectrum_source_key(w, o) != k);
  CHECK(spectrum_source_key(v, options_for(SpectrumStorage::kHalf)) != k);
  CHECK(spectrum_source_key(v, options_for(SpectrumStorage::kFloat32, 0.5)) != k);
  CHECK(spectrum_source_key(v, options_for(SpectrumStorage::kFloat32, 0.2, "kb6")) != k);
  CHECK(spectrum_source_key(v, options_for(SpectrumStorage::kFloat32, 0.2, "es6-pre")) != k);
}

TEST_CASE("a damaged, truncated or foreign spectrum file is refused with its reason", "[spectrum_file]") {
  TempDir tmp("fwvr_spectrum_file", "damaged");
  const Volume v = random_volume({12, 9, 8}, {1, 1, 1}, 3);
  const SpectrumOptions o = options_for(SpectrumStorage::kInt16);
  const uint64_t key = spectrum_source_key(v, o);
  const std::string good = tmp / "good.fwspec", bad = tmp / "bad.fwspec";
  save_spectrum(Spectrum::build(v, o), key, good);
  const std::vector<char> bytes = read_bytes(good);
  REQUIRE(bytes.size() > 4096);

  CHECK_THAT(error_of([&] { map_spectrum(good, key + 1); }), Catch::Contains("key mismatch"));

  std::vector<char> b = bytes;
  b.pop_back();
  write_bytes(bad, b);
  CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("truncated"));

  b = bytes;
  b[4096 + (b.size() - 4096) / 2] ^= 0x10;  // one value bit
  write_bytes(bad, b);
  CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("damaged"));

  b = bytes;
  b[0] = 'X';
  write_bytes(bad, b);
  CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("not a fwvr spectrum file"));

  // A version-1 file (written before the header held the storage error):
  // refused, so the cache builds it again (version at byte 12, after the
  // magic and the byte-order mark).
  b = bytes;
  const uint32_t old_version = 1;
  std::memcpy(b.data() + 12, &old_version, sizeof old_version);
  write_bytes(bad, b);
  CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("format version 1, this build reads 3"));

  // A header whose storage error is not a relative error (the value hash
  // does not cover the header): refused. It is the last field of the header,
  // found as the bytes of the good file's value.
  {
    const double measured = map_spectrum(good, key).storage_error();
    REQUIRE(measured > 0);
    size_t at = 0;
    for (size_t i = 0; i + sizeof measured <= 4096; ++i)
      if (std::memcmp(bytes.data() + i, &measured, sizeof measured) == 0) at = i;
    REQUIRE(at > 0);
    for (const double wrong : {-1.0, std::nan(""), 2.0}) {
      b = bytes;
      std::memcpy(b.data() + at, &wrong, sizeof wrong);
      write_bytes(bad, b);
      CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("bad storage error"));
    }
  }

  write_bytes(bad, std::vector<char>(100, 0));
  CHECK_THAT(error_of([&] { map_spectrum(bad, key); }), Catch::Contains("shorter than its header"));

  CHECK_THAT(error_of([&] { map_spectrum(tmp / "missing.fwspec", key); }), Catch::Contains("cannot open"));
  CHECK_THAT(error_of([&] { map_spectrum(tmp.dir.string(), key); }), Catch::Contains("regular file"));
}

TEST_CASE("the spectrum cache saves, maps, and rebuilds what it cannot use", "[spectrum_file]") {
  TempDir tmp("fwvr_spectrum_file", "cache");
  const std::string dir = tmp / "cache";  // created by the cache
  const Volume v = random_volume({12, 10, 9}, {1, 1, 1.5}, 7);
  const SpectrumOptions o = options_for(SpectrumStorage::kHalf);
  std::vector<std::string> log;
  const auto sink = [&](const std::string& line) { log.push_back(line); };
  const Spectrum reference = Spectrum::build(v, o);

  SpectrumSource source = SpectrumSource::kMapped;
  const Spectrum first = cached_spectrum(v, o, dir, sink, &source);
  CHECK(source == SpectrumSource::kSaved);
  CHECK(first.stored().borrowed());  // served from the file it saved
  CHECK(same_values(first, reference));
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir)) files.push_back(e.path());
  REQUIRE(files.size() == 1);  // no temporary left behind
  CHECK(files[0].extension() == ".fwspec");

  const Spectrum second = cached_spectrum(v, o, dir, sink, &source);
  CHECK(source == SpectrumSource::kMapped);
  CHECK(same_values(second, reference));
  CHECK(log.empty());

  // A damaged file: reported, rebuilt, replaced; the next start maps again.
  std::vector<char> b = read_bytes(files[0].string());
  b[b.size() - 3] ^= 0x01;
  write_bytes(files[0].string(), b);
  const Spectrum third = cached_spectrum(v, o, dir, sink, &source);
  CHECK(source == SpectrumSource::kSaved);
  CHECK(same_values(third, reference));
  REQUIRE(log.size() == 1);
  CHECK_THAT(log[0], Catch::Contains("damaged") && Catch::Contains("building the spectrum again"));
  cached_spectrum(v, o, dir, sink, &source);
  CHECK(source == SpectrumSource::kMapped);

  // A cache folder that cannot exist (under a regular file): built, kept in memory.
  log.clear();
  std::ofstream(tmp / "plain") << "x";
  const Spectrum fourth = cached_spectrum(v, o, tmp / "plain/cache", sink, &source);
  CHECK(source == SpectrumSource::kBuilt);
  CHECK_FALSE(fourth.stored().borrowed());
  CHECK(same_values(fourth, reference));
  REQUIRE(log.size() == 1);
  CHECK_THAT(log[0], Catch::Contains("serving the spectrum from memory"));
}

TEST_CASE("a second registry on the same cache maps the dataset a first one built", "[spectrum_file]") {
  TempDir tmp("fwvr_spectrum_file", "registry");
  const Volume v = random_volume({16, 12, 10}, {1, 1, 1}, 11);
  const SpectrumOptions o = options_for(SpectrumStorage::kFloat32);
  std::vector<std::string> lines;
  const auto progress = [&](const std::string& line) { lines.push_back(line); };
  DatasetRegistry one, two;
  one.add("vol", v, o, progress, tmp / "cache");
  REQUIRE_FALSE(lines.empty());
  CHECK_THAT(lines.back(), Catch::Contains("built, saved to the spectrum cache"));
  two.add("vol", v, o, progress, tmp / "cache");
  CHECK_THAT(lines.back(), Catch::Contains("mapped from the spectrum cache"));
  CHECK(same_values(one.find("vol")->spectrum, two.find("vol")->spectrum));
  CHECK(one.find("vol")->kernels == two.find("vol")->kernels);
}
