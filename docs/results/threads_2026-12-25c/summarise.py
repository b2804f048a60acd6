#!/usr/bin/env python3
"""Per kernel and tree, the median over all windows of run.sh's CSVs of the
two-thread ratio (ms_1 / ms_T, medians of a window's 9 pairs) and of
ratio_min (fastest over fastest), with quartiles and the window count; for
the after tree also over the windows where the machine left both threads
their cores (oncpu_T >= 0.95, eff_1 >= 0.95, one_cpu = 0) and the medians
of the time-split columns. No window is dropped from the first columns.
Medians with [quartiles]. Usage: summarise.py RUN_DIR"""
import csv
import statistics
import sys


def quart(xs):
    xs = sorted(xs)
    if len(xs) < 2:
        return f"{xs[0]:.2f}" if xs else "-"
    q = statistics.quantiles(xs, n=4)
    return f"{statistics.median(xs):.2f} [{q[0]:.2f}-{q[2]:.2f}]"


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


d = sys.argv[1]
before, after = rows(f"{d}/before.csv"), rows(f"{d}/after.csv")
kernels = list(dict.fromkeys(r["kernel"] for r in before + after))
print("kernel | windows before/after | before ratio | after ratio | before ratio_min (not printed by b501638) | after ratio_min | "
      "after, clean windows: n, ratio, ratio_min | after eff_T, work_T_over_1, wake_us, tail_us, finish_us | load1")
for k in kernels:
    b = [r for r in before if r["kernel"] == k]
    a = [r for r in after if r["kernel"] == k]
    c = [r for r in a if float(r["oncpu_T"]) >= 0.95 and float(r["eff_1"]) >= 0.95 and float(r["one_cpu"]) == 0]
    f = lambda rs, key: [float(r[key]) for r in rs]
    med = lambda rs, key: f"{statistics.median(f(rs, key)):.3g}" if rs else "-"
    loads = f(b + a, "load1_start")
    print(
        f"{k} | {len(b)}/{len(a)} | {quart(f(b, 'ratio'))} | {quart(f(a, 'ratio'))} | - | {quart(f(a, 'ratio_min'))} | "
        f"{len(c)}, {quart(f(c, 'ratio')) if c else '-'}, {quart(f(c, 'ratio_min')) if c else '-'} | "
        f"{med(a, 'eff_T')}, {med(a, 'work_T_over_1')}, {med(a, 'wake_us')}, {med(a, 'tail_us')}, "
        f"{med(a, 'finish_us')} | {min(loads):.2f}-{max(loads):.2f}")
print()
print("quiet windows only (foreign_cpu < 0.1 in both trees' own column: other processes used under a tenth of the CPUs)")
print("kernel | windows before/after | before ratio | after ratio | after ratio_min")
for k in kernels:
    q = lambda rs: [float(r["ratio"]) for r in rs if r["kernel"] == k and float(r["foreign_cpu"]) < 0.1]
    qa = [float(r["ratio_min"]) for r in after if r["kernel"] == k and float(r["foreign_cpu"]) < 0.1]
    print(f"{k} | {len(q(before))}/{len(q(after))} | {quart(q(before)) if q(before) else '-'} | "
          f"{quart(q(after)) if q(after) else '-'} | {quart(qa) if qa else '-'}")
