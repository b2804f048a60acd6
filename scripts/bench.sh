#!/usr/bin/env bash
# The measured study: build the bench programs, run every one that exists,
# write CSV (and the figure images) into docs/results/, then draw the charts
# with scripts/plot_results.py.
#
#   scripts/bench.sh            default set (under 30 minutes on 2 cores)
#   scripts/bench.sh --quick    smoke run (under 3 minutes), into docs/results/quick/
#
# Environment: FWVR_BUILD_DIR (default build-study), FWVR_DATA_DIR (default
# ../shared/data next to the repository, for the CT head), FWVR_BENCH_TIMEOUT
# (seconds per bench program written by other studies, default 300, quick 90).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

quick=0
for arg in "$@"; do
  case "$arg" in
    --quick) quick=1 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "bench.sh: unknown argument $arg" >&2; exit 2 ;;
  esac
done

build=${FWVR_BUILD_DIR:-build-study}
data=${FWVR_DATA_DIR:-$root/../shared/data}
if [ "$quick" = 1 ]; then
  out=docs/results/quick
  other_timeout=${FWVR_BENCH_TIMEOUT:-90}
else
  out=docs/results
  other_timeout=${FWVR_BENCH_TIMEOUT:-300}
fi
mkdir -p "$out"

# ---- what the study needs beyond the build: matplotlib (apt only if missing)
pick_python() {
  for py in python3 /usr/bin/python3; do
    if command -v "$py" >/dev/null 2>&1 && "$py" -c 'import matplotlib' >/dev/null 2>&1; then
      echo "$py"; return 0
    fi
  done
  return 1
}
if ! python=$(pick_python); then
  echo "bench.sh: installing python3-matplotlib"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-matplotlib
  python=$(pick_python)
fi

# ---- machine
{
  echo "date: $(date -u '+%Y-%m-%d %H:%M:%S UTC')"
  echo "nproc: $(nproc)"
  echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')"
  echo "memory: $(grep -m1 MemTotal /proc/meminfo | awk '{printf "%.1f GiB", $2 / 1048576}')"
  echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"
  echo "compiler: $(c++ --version | head -1)"
  echo "commit: $(git rev-parse --short HEAD 2>/dev/null || echo unknown) (working tree may differ)"
  echo "set: $([ "$quick" = 1 ] && echo quick || echo default)"
} > "$out/machine.txt"
cat "$out/machine.txt"

# ---- build (only the bench programs; a target that does not build is skipped)
if [ ! -f "$build/build.ninja" ]; then
  cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DFWVR_BUILD_VIEWER=OFF
fi
built=()
for src in bench/*_bench.cpp; do
  stem=$(basename "$src" .cpp)
  exe="fwvr-${stem//_/-}"
  if cmake --build "$build" --target "$exe" >"$out/build_$exe.log" 2>&1; then
    built+=("$exe")
    rm -f "$out/build_$exe.log"
  else
    echo "bench.sh: NOTICE: $exe does not build now (see $out/build_$exe.log); skipped"
  fi
done

has() { local x; for x in "${built[@]}"; do [ "$x" = "$1" ] && return 0; done; return 1; }
run_step() {  # name, command...
  local name=$1; shift
  local t0=$SECONDS
  echo "bench.sh: running $name" >&2  # stderr: stdout may be a bench's CSV
  if "$@"; then
    echo "bench.sh: $name done in $((SECONDS - t0)) s" >&2
    echo "$name: $((SECONDS - t0)) s" >> "$out/machine.txt"
  else
    echo "bench.sh: NOTICE: $name failed or timed out (exit $?) after $((SECONDS - t0)) s" >&2
    echo "$name: FAILED after $((SECONDS - t0)) s" >> "$out/machine.txt"
  fi
}
bin="$build/bench"
q=(); [ "$quick" = 1 ] && q=(--quick)

# ---- this study's programs
if has fwvr-accuracy-bench; then
  run_step accuracy "$bin/fwvr-accuracy-bench" "${q[@]}" --csv "$out/accuracy.csv"
fi
if has fwvr-stability-bench; then
  run_step stability "$bin/fwvr-stability-bench" "${q[@]}" --out-dir "$out" --data-dir "$data"
fi
if has fwvr-tolerance-bench; then
  run_step tolerance "$bin/fwvr-tolerance-bench" "${q[@]}" --data "$data" --csv "$out/tolerance.csv"
fi
if has fwvr-figures-bench; then
  run_step figures "$bin/fwvr-figures-bench" "${q[@]}" --out-dir "$out"
fi

# ---- programs of the other studies (missing ones are skipped). `other EXE
# STDOUT ARGS...`: STDOUT is the CSV file its standard output goes to, or "-"
# for programs that write their own files (--csv PATH / PREFIX).
other() {
  local exe=$1 stdout=$2; shift 2
  if ! has "$exe"; then
    echo "bench.sh: NOTICE: $exe not present; skipped"
  elif [ "$stdout" = - ]; then
    run_step "$exe" timeout "$other_timeout" "$bin/$exe" "$@"
  else
    run_step "$exe" timeout "$other_timeout" "$bin/$exe" "$@" > "$out/$stdout"
  fi
}
if [ "$quick" = 1 ]; then
  other fwvr-slice-bench slice.csv 3 128
  other fwvr-wavelet-bench wavelet.csv 5
  other fwvr-link-bench link.csv --views 5
  other fwvr-scaling-bench - --max-n 128 --repeats 2 --csv "$out/scaling.csv"
else
  other fwvr-slice-bench slice.csv
  other fwvr-wavelet-bench wavelet.csv
  other fwvr-link-bench link.csv
  other fwvr-scaling-bench - --csv "$out/scaling.csv"
fi
other fwvr-splatting-bench splatting.csv "${q[@]}"
other fwvr-bandwidth-bench - "${q[@]}" --csv "$out/bandwidth_"
if [ "$quick" = 1 ]; then
  other fwvr-tls-bench - --reps 5 --sizes 64,256 --out "$out/tls.csv"
else
  other fwvr-tls-bench - --reps 41 --sizes 64,256,1024 --out "$out/tls.csv"
fi

# ---- charts
run_step plots "$python" scripts/plot_results.py "$out"
echo "bench.sh: results in $out"
