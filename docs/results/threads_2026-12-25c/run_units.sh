#!/bin/sh
# Where the two-thread views' time goes, unit by unit: per round, kernel and
# mode one process of this tree's fwvr-gather-profile-bench --alternate
# --threads 2 --reps 9 --windows WINDOWS --unit-log, modes
#   pairs    the run.sh order (a one-thread view, then a two-thread view)
#   blocked  --blocked (the 9 one-thread views, then the 9 two-thread views)
#   flush    --flush-mb 64 (the caller writes and reads 64 MiB before every
#            view: no view finds the one before's samples in its caches)
# Writes $OUT/<kernel>_<mode>_<round>.csv (units) and .out (the window
# lines), then units.py's table of all of them into $OUT/units.txt.
#   ROUNDS=4 OUT=... sh docs/results/threads_2026-12-25c/run_units.sh
NEW=${NEW:-build/bench/fwvr-gather-profile-bench}
ROUNDS=${ROUNDS:-4}
WINDOWS=${WINDOWS:-3}
N=${N:-256}
KERNELS=${KERNELS:-"nearest cubic kb4"}
MODES=${MODES:-"pairs blocked flush"}
OUT=${OUT:-docs/results/threads_2026-12-25c/units_$(date -u +%H%M)_n$N}
mkdir -p "$OUT"
for r in $(seq "$ROUNDS"); do
  for k in $KERNELS; do
    for m in $MODES; do
      case $m in
        pairs) extra= ;;
        blocked) extra=--blocked ;;
        flush) extra="--flush-mb 64" ;;
      esac
      "$NEW" --n "$N" --kernel "$k" --threads 2 --reps 9 --alternate --windows "$WINDOWS" $extra \
        --unit-log "$OUT/${k}_${m}_$r.csv" > "$OUT/${k}_${m}_$r.out" 2>/dev/null || exit 1
    done
  done
  uptime >> "$OUT/uptime.log"
done
python3 "$(dirname "$0")/units.py" "$OUT"/*.csv > "$OUT/units.txt"
