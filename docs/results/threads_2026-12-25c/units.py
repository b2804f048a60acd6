#!/usr/bin/env python3
"""Reads fwvr-gather-profile-bench --unit-log CSVs (one per process) and
prints per process: the CPUs the threads started on, and medians over the
pairs (one-thread view r, T-thread view r of the same window) of
  side1/side0   one-thread view: time of queue 1's units over queue 0's
  caller, worker  a thread's time in the T-thread view over the time the
                same units (side, index) took in the paired one-thread view
                (1: the units cost the same; > 1: slower on that thread)
  worker first4, later  the same for the worker's first 4 units and the rest
                (a cold start shows as first4 > later)
with [quartiles]. Usage: units.py FILE.csv ..."""
import csv
import statistics as st
import sys
from collections import Counter, defaultdict


def q(v):
    v = sorted(v)
    if not v:
        return "-"
    return f"{st.median(v):.3f} [{v[len(v) // 4]:.2f}-{v[(3 * len(v)) // 4]:.2f}]"


print("file | cpus 1-thread / caller / worker | side1/side0 | caller | worker | worker first4 | worker later")
for fn in sys.argv[1:]:
    rows = list(csv.DictReader(open(fn)))
    views = defaultdict(list)
    for r in rows:
        views[(int(r["window"]), int(r["rep"]), r["threads"] == "1")].append(r)
    cpus = [Counter(r["cpu"] for r in rows if r["seq"] == "0" and sel(r)) for sel in
            (lambda r: r["threads"] == "1", lambda r: r["threads"] != "1" and r["caller"] == "1",
             lambda r: r["threads"] != "1" and r["caller"] == "0")]
    side, res, first, later = [], defaultdict(list), [], []
    for (w, rep, one), rs in sorted(views.items()):
        if not one or (w, rep, False) not in views:
            continue
        c1 = {(r["side"], int(r["index"])): float(r["us"]) for r in rs}
        s0 = sum(v for (s, _), v in c1.items() if s == "0")
        s1 = sum(v for (s, _), v in c1.items() if s == "1")
        if s0 > 0:
            side.append(s1 / s0)
        for who in ("1", "0"):
            mine = [r for r in views[(w, rep, False)] if r["caller"] == who]

            def ratio(sel):
                a = sum(float(r["us"]) for r in mine if sel(r))
                b = sum(c1.get((r["side"], int(r["index"])), 0) for r in mine if sel(r))
                return a / b if b > 0 else None

            x = ratio(lambda r: True)
            if x:
                res[who].append(x)
            if who == "0":
                f, l = ratio(lambda r: int(r["seq"]) < 4), ratio(lambda r: int(r["seq"]) >= 4)
                if f and l:
                    first.append(f)
                    later.append(l)
    fmt = lambda c: "/".join(f"cpu{k}:{v}" for k, v in sorted(c.items()))
    print(f"{fn} | {' '.join(fmt(c) for c in cpus)} | {q(side)} | {q(res['1'])} | {q(res['0'])} | {q(first)} | {q(later)}")
