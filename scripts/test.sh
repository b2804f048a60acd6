#!/usr/bin/env bash
# The test command (README, .ci/run), in three parts (docs/testing.md):
#  1. the suite, Release: configure build/, build everything, run every ctest
#     test under Xvfb (the viewer's smoke test needs a display; Mesa's
#     llvmpipe renders);
#  2. the suite again under AddressSanitizer + UBSan: build-fuzz/ (clang 14,
#     the build the fuzz harnesses use, built by scripts/fuzz.sh --build),
#     less the tests in SANITIZE_EXCLUDE;
#  3. every libFuzzer harness for a short bounded time (scripts/fuzz.sh,
#     FWVR_CI_FUZZ_SECONDS each, default 20).
# Each part prints its wall time.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
t0=$(date +%s)
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release ${FWVR_CMAKE_ARGS:-}
cmake --build build -j "$(nproc)"
xvfb-run -a -s "-screen 0 1280x1024x24" ctest --test-dir build -j "$(nproc)" --output-on-failure --timeout 900
t1=$(date +%s)
echo "test.sh: Release build and suite: $(( t1 - t0 )) s"

# Left out under the sanitizers (each runs in part 1), with the reason:
#  - the two [slow] cases (a 512^3 spectrum, the CT head in int16 storage:
#    minutes and GBs under ASan's slowdown and shadow memory);
#  - the tests whose bounds are times on a shaped link (bounds for an
#    uninstrumented build);
#  - the three brute-force references that took 60 s to minutes under ASan
#    (the direct DFT of the spectrum, ray integration through a random
#    volume, the 3-D DWT round trip): arithmetic on buffers the other tests
#    of their files also run through;
#  - file descriptors run out on purpose: the sanitizer runtime needs a
#    pipe() for its own memory-access check, and without one UBSan's vptr
#    check calls every live object's vptr invalid (the report "fmt buffer:
#    invalid vptr" in fwvr-server; the same report from a 15-line program
#    once its descriptors are used up).
SANITIZE_EXCLUDE='a 512\^3 volume in half storage|int16 storage of the CT head|128 kbit/s|link shaping|the shaper delays'
SANITIZE_EXCLUDE+='|Spectrum::at equals the direct DFT|oblique rays through a random volume|3-D DWT reconstructs'
SANITIZE_EXCLUDE+='|out of file descriptors'
scripts/fuzz.sh --build
. tests/sanitize/options.sh
xvfb-run -a -s "-screen 0 1280x1024x24" ctest --test-dir build-fuzz -j "$(nproc)" --output-on-failure \
  --timeout 900 -E "$SANITIZE_EXCLUDE"
t2=$(date +%s)
echo "test.sh: ASan + UBSan build and suite: $(( t2 - t1 )) s"

scripts/fuzz.sh --seconds "${FWVR_CI_FUZZ_SECONDS:-20}"
echo "test.sh: fuzz harnesses: $(( $(date +%s) - t2 )) s; total $(( $(date +%s) - t0 )) s (after install_deps)"
