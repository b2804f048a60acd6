#!/bin/sh
# Two-thread scaling before (baseline binary /work/wt/baseline, 4d58424) and after (this
# tree), interleaved: per round and kernel one process of each binary in
# turn (the first of the two alternating by round), each running fwvr-gather-profile-bench --alternate (WINDOWS windows
# of 9 pairs of a one-thread and a two-thread view). Every CSV line is
# prefixed with tree, round and the 1-minute load average when its process
# started. Writes $OUT/before.csv (the baseline's columns) and
# $OUT/after.csv (this tree's, see bench/gather_profile_bench.cpp), and
# the after binary's per-process summaries (stderr) in summary_after.txt.
# Run from the repository root:
#   ROUNDS=5 WINDOWS=3 N=256 sh docs/results/threads_2026-12-25c/run.sh
# then python3 docs/results/threads_2026-12-25c/summarise.py $OUT
BASE=${BASE:-/work/wt/baseline/build/bench/fwvr-gather-profile-bench}
NEW=${NEW:-build/bench/fwvr-gather-profile-bench}
ROUNDS=${ROUNDS:-5}
WINDOWS=${WINDOWS:-3}
N=${N:-256}
KERNELS=${KERNELS:-"nearest linear cubic bspline kb4 kb6 es6"}
OUT=${OUT:-docs/results/threads_2026-12-25c/run_$(date -u +%H%M)_n$N}
mkdir -p "$OUT"
for r in $(seq "$ROUNDS"); do
  for k in $KERNELS; do
    # Which binary goes first alternates by round.
    if [ $((r % 2)) = 1 ]; then order="before after"; else order="after before"; fi
    for tree in $order; do
      if [ "$tree" = before ]; then bin=$BASE; else bin=$NEW; fi
      load=$(cut -d' ' -f1 /proc/loadavg)
      "$bin" --n "$N" --kernel "$k" --threads 2 --reps 9 --alternate --windows "$WINDOWS" > "$OUT/.tmp" \
        2>> "$OUT/summary_$tree.txt" || exit 1
      if [ ! -s "$OUT/$tree.csv" ]; then
        head -n 1 "$OUT/.tmp" | sed 's/^/tree,round,load1_start,/' > "$OUT/$tree.csv"
      fi
      tail -n +2 "$OUT/.tmp" | sed "s/^/$tree,$r,$load,/" >> "$OUT/$tree.csv"
    done
  done
  uptime >> "$OUT/uptime.log"
done
rm -f "$OUT/.tmp"
