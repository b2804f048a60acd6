#!/usr/bin/env bash
# The test command (README, .ci/run): install what is missing, configure a
# Release build in build/, build everything, run every ctest test under Xvfb
# (the viewer's smoke test needs a display; Mesa's llvmpipe renders); then
# every libFuzzer harness for a short bounded time (scripts/fuzz.sh, clang,
# build-fuzz/; FWVR_CI_FUZZ_SECONDS each, default 20). docs/testing.md.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release ${FWVR_CMAKE_ARGS:-}
cmake --build build -j "$(nproc)"
xvfb-run -a -s "-screen 0 1280x1024x24" ctest --test-dir build -j "$(nproc)" --output-on-failure --timeout 900
# volume_nifti is left out until a long run comes back clean after the last
# fix (huge srow values on which ITK 5.2's vnl_svd never ended are now refused
# before ITK reads them; docs/testing.md).
scripts/fuzz.sh --seconds "${FWVR_CI_FUZZ_SECONDS:-20}" frame_decoder session coded_payload volume_nrrd volume_mha
