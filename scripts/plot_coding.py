#!/usr/bin/env python3
"""Charts and tables of fwvr-coding-bench (docs/results.md, "Coded stream").

Usage: plot_coding.py DIR   (reads DIR/coding_rd.csv and DIR/coding_times.csv,
writes DIR/coding_rd_<dataset>.png/.svg, prints the markdown tables).

Ratio to JPEG 2000: for every view (dataset, size, direction) and method, the
bytes needed for a PSNR target are read off the method's curve (points sorted
by bytes, PSNR made non-decreasing, log(bytes) interpolated linearly in dB);
the ratio is method bytes / JPEG 2000 bytes at the same target on the same
view. Tables give the median and the range over the views.
"""
import csv
import math
import os
import statistics
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

TARGETS = [30, 35, 40, 45, 50, 55, 60, 65, 70, 75]


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def bytes_at(points, target):
    """Bytes for `target` dB on a curve of (bytes, psnr); None outside it."""
    pts = sorted(points)
    best = -1e9
    env = []
    for b, p in pts:
        best = max(best, p)
        env.append((b, best))
    for i, (b, p) in enumerate(env):
        if p >= target:
            if i == 0:
                return None if p > target + 0.5 else b
            b0, p0 = env[i - 1]
            if p == p0:
                return b
            t = (target - p0) / (p - p0)
            return math.exp(math.log(b0) + t * (math.log(b) - math.log(b0)))
    return None


def curves(rows):
    """{(dataset, size, direction): {method label: [(bytes, psnr)]}}"""
    out = defaultdict(lambda: defaultdict(list))
    for r in rows:
        label = r["method"] + ("_" + r["wavelet"] if r["wavelet"] else "")
        out[(r["dataset"], int(r["size"]), r["direction"])][label].append((float(r["bytes"]), float(r["psnr_db"])))
    return out


def main(d):
    rows = read(os.path.join(d, "coding_rd.csv"))
    views = curves(rows)
    datasets = sorted({k[0] for k in views})
    styles = {"jpeg2000": ("k", "-", "o"), "htj2k": ("tab:gray", "--", "s"), "jpegxl": ("tab:purple", ":", "^")}
    wcol = {"haar": "tab:red", "haar-unpredicted": "tab:pink", "spline2": "tab:orange", "spline2-unpredicted": "tab:brown", "cdf97": "tab:blue"}
    for ds in datasets:
        keys = sorted(k for k in views if k[0] == ds and k[2] == "oblique")
        if not keys:
            continue
        fig, axes = plt.subplots(1, len(keys), figsize=(6.5 * len(keys), 5), squeeze=False)
        for ax, key in zip(axes[0], keys):
            for label, pts in sorted(views[key].items()):
                pts = sorted(pts)
                xs, ys = [p[0] for p in pts], [p[1] for p in pts]
                if label in styles:
                    c, ls, m = styles[label]
                    ax.plot(xs, ys, color=c, linestyle=ls, marker=m, ms=3, label=label)
                elif label.startswith("fwvr_coded"):
                    w = label.split("_")[2]
                    # (the Haar stream without prediction, for comparison: thinner, dotted)
                    plain = w.endswith("-unpredicted")
                    ax.plot(xs, ys, color=wcol[w], linewidth=0.9 if plain else 1.6,
                            linestyle=":" if plain else "-", label=label)
                elif label.startswith("fwvr_raw"):
                    w = label.split("_")[2]
                    ax.plot(xs, ys, color=wcol[w], linestyle="--", marker="x", ms=5, linewidth=0.8, label=label)
            ax.set_xscale("log")
            ax.set_ylim(15, 100)
            ax.set_xlabel("bytes")
            ax.set_ylabel("PSNR (dB, 16-bit units over the render's range)")
            ax.set_title(f"{ds}, {key[1]}^2, oblique view")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        for ext in ("png", "svg"):
            fig.savefig(os.path.join(d, f"coding_rd_{ds}.{ext}"), dpi=110)
        plt.close(fig)

    # Ratio tables: per dataset and method, median [min, max] over the views.
    methods = sorted({m for v in views.values() for m in v if m not in ("jpeg2000", "jpeg2000_lossless")})
    print("### Bytes relative to JPEG 2000 at the same PSNR (median [min-max] over the views)\n")
    for ds in datasets:
        print(f"**{ds}**\n")
        print("| method | " + " | ".join(f"{t} dB" for t in TARGETS) + " |")
        print("|---|" + "---|" * len(TARGETS))
        for m in methods:
            cells = []
            for t in TARGETS:
                rs = []
                for key, v in views.items():
                    if key[0] != ds or m not in v or "jpeg2000" not in v:
                        continue
                    a, j = bytes_at(v[m], t), bytes_at(v["jpeg2000"], t)
                    if a is not None and j is not None:
                        rs.append(a / j)
                cells.append(f"{statistics.median(rs):.2f} [{min(rs):.2f}-{max(rs):.2f}]" if rs else "-")
            print(f"| {m} | " + " | ".join(cells) + " |")
        print()

    # The whole-stream check and the times.
    times = read(os.path.join(d, "coding_times.csv"))
    print("### Whole coded stream against a lossless JPEG 2000 of the 16-bit image\n")
    print("| dataset | size | direction | wavelet | stream bytes | final PSNR | lossless J2K bytes | check |")
    print("|---|---|---|---|---|---|---|---|")
    for r in times:
        ok = float(r["final_psnr_db"]) >= 75 and int(r["stream_bytes"]) <= int(r["j2k_lossless_bytes"])
        print(f"| {r['dataset']} | {r['size']} | {r['direction']} | {r['wavelet']} | {r['stream_bytes']} | "
              f"{float(r['final_psnr_db']):.1f} | {r['j2k_lossless_bytes']} | {'yes' if ok else 'NO'} |")
    print()
    print("### Times (thread CPU ms, one thread; ratios in the same run)\n")
    print("| size | wavelet | slice cubic / default (method) | encode / slice cubic | encode / slice default "
          "| encode adaptive / slice cubic | lazy bytes / adaptive | encode 2 KB / slice cubic | c2r "
          "| refresh mean / max | full decode | OpenJPEG decode r25 / r6 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    groups = defaultdict(list)
    for r in times:
        groups[(int(r["size"]), r["wavelet"])].append(r)

    def ratio(rs, num, den):
        vals = [float(x[num]) / float(x[den]) for x in rs if x.get(num) not in (None, "", "nan") and
                x.get(den) not in (None, "", "nan")]
        return statistics.median(vals) if vals else float("nan")

    for (size, w), rs in sorted(groups.items()):
        def med(k):
            vals = [float(x[k]) for x in rs if x.get(k) not in (None, "", "nan")]
            return statistics.median(vals) if vals else float("nan")
        methods = "/".join(sorted({x.get("default_method", "") for x in rs}))
        print(f"| {size} | {w} | {med('slice_ms'):.2f} / {med('slice_default_ms'):.2f} ({methods}) | "
              f"{ratio(rs, 'encode_ms', 'slice_ms'):.2f} | {ratio(rs, 'encode_ms', 'slice_default_ms'):.2f} | "
              f"{ratio(rs, 'encode_adaptive_ms', 'slice_ms'):.2f} | "
              f"{ratio(rs, 'stream_bytes', 'stream_bytes_adaptive'):.4f} | "
              f"{ratio(rs, 'encode_2k_ms', 'slice_ms'):.2f} | {med('c2r_ms'):.2f} | "
              f"{med('refresh_mean_ms'):.2f} / {med('refresh_max_ms'):.2f} | {med('decode_full_ms'):.1f} | "
              f"{med('opj_decode_r25_ms'):.1f} / {med('opj_decode_r6_ms'):.1f} |")
    loads = [float(x["load1"]) for x in times if x.get("load1") not in (None, "", "nan")]
    if loads:
        print(f"\nLoad average (1 min) when the views' timings began: {min(loads):.1f}-{max(loads):.1f} "
              f"(median {statistics.median(loads):.1f}).")
    print("\nMedians over the views; a ratio is taken per view (both times from the same view of the run).")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/results")
