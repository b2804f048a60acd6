#!/usr/bin/env bash
# Builds the libFuzzer harnesses (tests/fuzz/, clang + ASan + UBSan, in
# build-fuzz/) and runs each for a bounded time (docs/testing.md). The same
# build holds the whole test suite under the sanitizers (scripts/test.sh
# builds it with --build and runs its ctest).
#
#   scripts/fuzz.sh                  every harness for 1 hour (FWVR_FUZZ_SECONDS)
#   scripts/fuzz.sh --seconds 20     every harness for 20 s (what CI runs)
#   scripts/fuzz.sh --seconds 14400 session frame_decoder   chosen harnesses, 4 h each
#   scripts/fuzz.sh --jobs 2 ...     libFuzzer -fork=2 (two processes per harness)
#   scripts/fuzz.sh --seeds          rewrite tests/fuzz/corpus/ with fwvr-fuzz-seeds
#   scripts/fuzz.sh --build          build everything in build-fuzz/ (suite too), run nothing
#
# Each run starts from the seed corpus (tests/fuzz/corpus/<name>/, read only)
# and keeps what it finds in build-fuzz/corpus/<name>/ (kept between runs, so
# long soaks resume). A crash, leak, sanitizer report, timeout (-timeout 25 s
# per input) or out-of-memory (-rss_limit_mb 2048, -malloc_limit_mb 1024: a
# size not checked before allocating) writes the input to
# build-fuzz/artifacts/<name>-*, fails the script, and should be copied into
# tests/fuzz/corpus/<name>/ with the fix, where the ordinary suite replays it.
# The last lines are one row per harness: executions, executions per second,
# corpus size.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="${FWVR_FUZZ_SECONDS:-3600}"
jobs=1
seeds=0
build_all=0
names=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --seeds) seeds=1; shift ;;
    --build) build_all=1; shift ;;
    -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) names+=("$1"); shift ;;
  esac
done
all=(frame_decoder session coded_payload volume_nrrd volume_nifti volume_mha)
[ "${#names[@]}" -gt 0 ] || names=("${all[@]}")

launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
start=$(date +%s)
# Tests and viewer on, so this one build also serves the sanitized suite;
# benchmark programs off (the suite needs only bench/'s baselines library).
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=Debug -DFWVR_FUZZ=ON \
  -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 "${launcher[@]}" \
  -DFWVR_BUILD_TESTS=ON -DFWVR_BUILD_BENCH=OFF -DFWVR_BUILD_VIEWER=ON >/dev/null
# Catch2's test discovery runs each test binary at build time: under the
# sanitizers' options too.
. tests/sanitize/options.sh
if [ "$build_all" = 1 ]; then
  nice -n 5 cmake --build build-fuzz -j "$(nproc)"
  echo "fuzz.sh: build-fuzz/ (harnesses and suite) built in $(( $(date +%s) - start )) s"
  exit 0
fi
nice -n 5 cmake --build build-fuzz -j "$(nproc)" --target fuzzers
echo "fuzz.sh: harnesses built in $(( $(date +%s) - start )) s"

if [ "$seeds" = 1 ]; then
  rm -rf tests/fuzz/corpus.new
  build-fuzz/tests/fuzz/fwvr-fuzz-seeds tests/fuzz/corpus.new
  for d in tests/fuzz/corpus.new/*; do
    rm -rf "tests/fuzz/corpus/$(basename "$d")"
    mkdir -p tests/fuzz/corpus
    mv "$d" "tests/fuzz/corpus/$(basename "$d")"
  done
  rmdir tests/fuzz/corpus.new
  exit 0
fi

mkdir -p build-fuzz/artifacts build-fuzz/logs
summary=()
failed=0
for name in "${names[@]}"; do
  extra=()
  case "$name" in
    coded_payload) max_len=16384 ;;
    # Threads and Asio's recycling allocators keep memory from one input to
    # the next, so libFuzzer's per-input leak check (a full LSan scan, ~100
    # ms) ran after nearly every input: 10 exec/s instead of 200. Leaks are
    # still checked when the process exits.
    session) max_len=4096; extra=(-detect_leaks=0) ;;
    *) max_len=4096 ;;
  esac
  work="build-fuzz/corpus/$name"
  mkdir -p "$work"
  log="build-fuzz/logs/$name.log"
  fork=()
  [ "$jobs" -gt 1 ] && fork=(-fork="$jobs" -ignore_crashes=0)
  echo "fuzz.sh: $name for $seconds s (log: $log)"
  set +e
  nice -n 5 "build-fuzz/tests/fuzz/fuzz_$name" "${fork[@]}" "${extra[@]}" -max_total_time="$seconds" -timeout=25 \
    -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len="$max_len" -print_final_stats=1 \
    -artifact_prefix="build-fuzz/artifacts/$name-" "$work" "tests/fuzz/corpus/$name" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  [ -n "$execs" ] || execs=$(grep -o '^#[0-9]*' "$log" | tail -1 | tr -d '#')
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  files=$(find "$work" -type f | wc -l)
  if [ "$rc" -ne 0 ]; then
    failed=1
    echo "fuzz.sh: $name FAILED (exit $rc); the report:" >&2
    grep -m1 -B2 -A40 -E 'ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)|runtime error|SUMMARY' "$log" >&2 || tail -40 "$log" >&2
    summary+=("$(printf '%-14s %8s s  %10s execs  %7s exec/s  corpus %5s  CRASH (exit %s, artifact in build-fuzz/artifacts/)' \
      "$name" "$seconds" "${execs:-?}" "${rate:-?}" "$files" "$rc")")
  else
    summary+=("$(printf '%-14s %8s s  %10s execs  %7s exec/s  corpus %5s  no crash' \
      "$name" "$seconds" "${execs:-?}" "${rate:-?}" "$files")")
  fi
done
echo "fuzz.sh: load average $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%s\n' "${summary[@]}"
exit "$failed"
