#pragma once
// Spectrum files: a built Spectrum saved once and mapped back read-only, so
// that a server restarted, or a second replica on the same host, starts in
// the time it takes to read and hash the volume instead of rebuilding the
// spectrum (15-25 s for a 512^3 volume), and replicas share one copy of the
// values through the page cache (MAP_SHARED, PROT_READ).
//
// File layout (version 2, host byte order, refused on a host of the other
// order): a 4096-byte header (magic "FWVRSPEC", a byte-order mark, the
// version, the source key, the volume's dims and spacing, the build's pad,
// storage and kernel, the storage's scale and offset, row_len, the value
// bytes and their hash, the storage error the build measured), then the raw values at offset 4096 (page aligned),
// exactly as StoredSpectrum holds them. The file's size must be 4096 plus the
// value bytes; the hash (the same 64-bit mix as the source key) is checked
// on every map, so a truncated, torn or edited file is refused, never served.
//
// Cache folder (--spectrum-cache DIR): the file of a build is
// DIR/<source key as 16 hex digits>.fwspec, the key a hash of everything the
// values depend on: the voxels, the dims, the spacing, the pad, the storage,
// the kernel and the file format version. Writes go to a temporary file in
// DIR, then rename(2), so a reader never sees half a file and two replicas
// building at once both leave a whole one. A mapped file must only ever be
// replaced that way: truncating or rewriting it in place under a running
// server would hand that server SIGBUS or changed values.

#include <cstdint>
#include <functional>
#include <string>

#include "server/spectrum.h"
#include "server/volume.h"

namespace fwvr {

// Hash of the build's inputs (see above).
uint64_t spectrum_source_key(const Volume& volume, const SpectrumOptions& options);

// Writes `spectrum` to `path` (through a temporary file and a rename).
// Throws fwvr::Error when the file cannot be written.
void save_spectrum(const Spectrum& spectrum, uint64_t source_key, const std::string& path);

// Maps `path` and checks it against `source_key`, the header's own
// consistency and the value hash. Throws fwvr::Error naming the file and the
// first thing that does not match.
Spectrum map_spectrum(const std::string& path, uint64_t source_key);

// How cached_spectrum got its spectrum: built and kept in memory (the cache
// could not be used), built and saved (served from the file), or mapped
// from a file already there.
enum class SpectrumSource { kBuilt, kSaved, kMapped };

// The spectrum of `volume` from the cache folder `dir`: mapped when a valid
// file for its key is there; otherwise built, saved there and mapped back (so
// a first replica also serves from the page cache). A file that fails its
// checks, or a folder that cannot be written, is reported through `log` and
// the spectrum is built as without a cache. Throws fwvr::Error only for what
// Spectrum::build refuses.
Spectrum cached_spectrum(const Volume& volume, const SpectrumOptions& options, const std::string& dir,
                         const std::function<void(const std::string&)>& log, SpectrumSource* source = nullptr);

}  // namespace fwvr
