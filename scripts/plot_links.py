#!/usr/bin/python3
"""Charts of the slow-link and peer sections of the study.

Reads the CSV files of fwvr-bandwidth-bench (docs/results/links_*.csv, rd.csv,
interaction*.csv) and scripts/peers.sh (docs/results/peers.csv) and writes
PNG + SVG next to them. Importable: scripts/plot_results.py calls plot_all(dir);
run alone: scripts/plot_links.py [docs/results]. Needs matplotlib (Debian
python3-matplotlib; /usr/bin/python3). A missing CSV skips its chart.
"""

import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


# File name prefix of the bench's CSV inside the results folder: "" when
# run as `fwvr-bandwidth-bench --csv DIR/`, "bandwidth_" under a driver that
# passes --csv DIR/bandwidth_ (resolved by plot_all).
PREFIX = ""


def read_csv(path):
    if not os.path.exists(path) and os.path.basename(path) != "peers.csv":
        alt = os.path.join(os.path.dirname(path), PREFIX + os.path.basename(path))
        path = alt if os.path.exists(alt) else path
    if not os.path.exists(path):
        print(f"plot_links: {path} missing, chart skipped", file=sys.stderr)
        return None
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def save(fig, out_dir, stem):
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(out_dir, f"{stem}.{ext}"), dpi=120, bbox_inches="tight")
    plt.close(fig)
    print(f"plot_links: wrote {stem}.png/.svg", file=sys.stderr)


def plot_link_stages(out_dir):
    """Stage time against wire bytes per link, with the bytes/rate + latency line."""
    rows = read_csv(os.path.join(out_dir, "links_stages.csv"))
    if not rows:
        return
    links = sorted({(num(r["kbps"]), num(r["latency_ms"])) for r in rows})
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, kbps in zip(axes, sorted({k for k, _ in links})):
        for (k, lat), colour in zip([x for x in links if x[0] == kbps], ("C0", "C1", "C2")):
            sel = [r for r in rows if num(r["kbps"]) == k and num(r["latency_ms"]) == lat]
            b = [num(r["wire_bytes"]) for r in sel]
            ax.plot(b, [num(r["ms"]) for r in sel], "o-", color=colour, label=f"measured, {lat:.0f} ms latency")
            xs = [0] + b
            ax.plot(xs, [x * 8 / k + lat for x in xs], "--", color=colour, alpha=0.6,
                    label=f"bytes·8/rate + {lat:.0f} ms")
            for r in sel:
                ax.annotate(f"s{r['stage']}", (num(r["wire_bytes"]), num(r["ms"])), fontsize=7,
                            textcoords="offset points", xytext=(4, -8))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bytes received (wire, cumulative)")
        ax.set_ylabel("ms since request")
        ax.set_title(f"{kbps / 1000:g} Mbit/s" if kbps >= 1000 else f"{kbps:g} kbit/s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"fwvr stages, {rows[0]['size']}² view, J = {rows[0]['levels']}, in-process shaper on loopback")
    save(fig, out_dir, "links_stages")


def plot_table1(out_dir):
    """The paper's Table I recomputed: seconds per item at 128 kbit/s and 1 Mbit/s."""
    rows = read_csv(os.path.join(out_dir, "links_table1.csv"))
    if not rows:
        return
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=False)
    sizes = sorted({int(r["size"]) for r in rows})
    for ax, (col, mcol, title) in zip(axes, (("s_128k_wire", "measured_128k_s", "128 kbit/s"),
                                              ("s_1m_wire", "measured_1m_s", "1 Mbit/s"))):
        labels, width = [], 0.8 / len(sizes)
        items = [(r["item"], r["level"]) for r in rows if int(r["size"]) == sizes[0]]
        for i, m in enumerate(sizes):
            sel = [r for r in rows if int(r["size"]) == m]
            vals = []
            for r in sel:
                v = num(r[col]) if r[col] else num(r[col.replace("wire", "paper")])
                vals.append(v)
            xs = [j + i * width for j in range(len(sel))]
            ax.bar(xs, vals, width, label=f"M = {m}")
            for x, r in zip(xs, sel):
                if not math.isnan(num(r[mcol])):
                    ax.plot(x, num(r[mcol]), "k_", markersize=12)
        for it, lv in items:
            labels.append({"full_8bit": "full 8-bit", "full_16bit": "full 16-bit", "approximation": f"A_{lv}",
                           "details": f"D*_{lv}", "stream_total": "whole stream"}[it])
        ax.set_xticks([j + 0.4 - width / 2 for j in range(len(items))])
        ax.set_xticklabels(labels, rotation=30, fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("seconds (bytes·8/rate; black: measured)")
        ax.set_title(f"Table I recomputed, {title}")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    save(fig, out_dir, "links_table1")


def plot_rd(out_dir):
    """PSNR against bytes for the fwvr stages and for sending the render whole."""
    rows = read_csv(os.path.join(out_dir, "rd.csv"))
    if not rows:
        return
    style = {"fwvr": ("o-", "C3"), "fwvr_deflate": ("o:", "C5"), "raw": ("s", "C7"), "png16": ("D", "C2"), "exr": ("^", "C4"),
             "jpeg2000_layers": ("x-", "C0"), "jpeg2000_resolutions": ("+-", "C1")}
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for ax, col, title in ((axes[0], "psnr_render_db", "against the server's float render (coding loss)"),
                           (axes[1], "psnr_analytic_db", "against the exact analytic projection")):
        for method in style:
            sel = [r for r in rows if r["method"] == method]
            if not sel:
                continue
            fmt, colour = style[method]
            ys = [min(num(r[col]), 120) for r in sel]
            ax.plot([num(r["bytes"]) for r in sel], ys, fmt, color=colour, label=method)
        ax.set_xscale("log")
        ax.set_xlabel("bytes sent")
        ax.set_ylabel("PSNR (dB, peak = reference range; lossless capped at 120)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    save(fig, out_dir, "rd")


def plot_interaction(out_dir):
    """Drag: frames per second, request -> first image, wasted bytes; resume latency."""
    rows = read_csv(os.path.join(out_dir, "interaction.csv"))
    resume = read_csv(os.path.join(out_dir, "interaction_resume.csv"))
    if not rows and not resume:
        return
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    if rows:
        short = {"every_tick": "each move", "one_in_flight": "1 in flight"}
        labels = [f"{num(r['kbps']):g}k/{num(r['latency_ms']):g}ms {short.get(r.get('policy', ''), '')}"
                  for r in rows]
        xs = range(len(rows))
        axes[0].bar(xs, [num(r["fps"]) for r in rows], color="C0")
        axes[0].axhline(num(rows[0]["hz"]), color="k", ls="--", lw=1, label="request rate")
        axes[0].set_xticks(list(xs))
        axes[0].set_xticklabels(labels, fontsize=7, rotation=45, ha="right")
        axes[0].set_ylabel("images shown per second while dragging")
        axes[0].legend(fontsize=8)
        axes[1].bar([x - 0.2 for x in xs], [num(r["first_image_median_ms"]) for r in rows], 0.4, label="median")
        axes[1].bar([x + 0.2 for x in xs], [num(r["first_image_max_ms"]) for r in rows], 0.4, label="max")
        axes[1].plot(list(xs), [num(r["approx_model_ms"]) for r in rows], "k_", markersize=20,
                     label="approximation bytes·8/rate + latency")
        axes[1].set_xticks(list(xs))
        axes[1].set_xticklabels(labels, fontsize=7, rotation=45, ha="right")
        axes[1].set_ylabel("request → first image (ms)")
        axes[1].legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2)
    if resume:
        for kbps, colour in ((128.0, "C3"), (1000.0, "C0")):
            sel = [r for r in resume if num(r["kbps"]) == kbps]
            axes[2].plot([num(r["delay_ms"]) for r in sel], [num(r["first_image_ms"]) for r in sel], "o-",
                         color=colour, label=f"{kbps:g} kbit/s: first interacting image")
            axes[2].plot([num(r["delay_ms"]) for r in sel], [num(r["approx_model_ms"]) for r in sel], "--",
                         color=colour, alpha=0.6, label=f"{kbps:g} kbit/s: its own bytes·8/rate")
        axes[2].set_xlabel("delay after the settled request (ms)")
        axes[2].set_ylabel("ms")
        axes[2].set_title("resume: interacting request behind a settled view", fontsize=10)
        axes[2].legend(fontsize=7)
        axes[2].grid(True, alpha=0.3)
    save(fig, out_dir, "interaction")


def plot_peers(out_dir):
    """Peers: time per image and NRMSE against the analytic projection."""
    rows = read_csv(os.path.join(out_dir, "peers.csv"))
    if not rows:
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    labels = [r["peer"] for r in rows]
    axes[0].bar(labels, [num(r["ms"]) for r in rows], color="C0")
    axes[0].set_ylabel("ms per image (one thread)")
    axes[0].set_yscale("log")
    axes[1].bar(labels, [num(r["nrmse"]) for r in rows], color="C1")
    axes[1].set_ylabel("NRMSE against the analytic projection")
    for ax in axes:
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    save(fig, out_dir, "peers")


def plot_ttq(out_dir, files="", chart="ttq"):
    """Time to quality (protocol v3): PSNR against time since the request for
    the coded stream and the raw bands, one row per dataset and view size,
    one column per rate, with JPEG 2000's model time (its bytes for that PSNR
    / rate + round trip + 20 ms) as markers. CSVs from before the dataset
    columns are the phantom at 256^2. `files`: a file name prefix of another
    run (e.g. "bandwidth_mr_iguana_"), drawn as `chart`."""
    if files:
        curve_path = os.path.join(out_dir, files + "ttq_curve.csv")
        if not os.path.exists(curve_path):
            return  # that run is optional
    curve = read_csv(os.path.join(out_dir, files + "ttq_curve.csv"))
    summary = read_csv(os.path.join(out_dir, files + "ttq.csv"))
    if not curve or not summary:
        return

    def case(r):
        return (r.get("dataset", "phantom"), int(num(r.get("size", 256))))

    cases = sorted({case(r) for r in curve}, key=lambda c: (c[0] != "phantom", c[0], c[1]))
    rates = sorted({num(r["kbps"]) for r in curve})
    fig, axes = plt.subplots(len(cases), len(rates), figsize=(6 * len(rates), 3.6 * len(cases)), squeeze=False)
    for row, c in zip(axes, cases):
        for ax, kbps in zip(row, rates):
            for mode, style in (("embedded", "-"), ("raw", "--")):
                rows = [r for r in curve if case(r) == c and num(r["kbps"]) == kbps and r["mode"] == mode]
                if not rows:
                    continue
                label = "fwvr coded" if mode == "embedded" else "fwvr raw int16"
                ax.step([num(r["ms"]) for r in rows], [min(num(r["psnr_render_db"]), 90) for r in rows], style,
                        where="post", label=label)
            j2k = [r for r in summary if case(r) == c and num(r["kbps"]) == kbps and r["mode"] == "embedded"]
            ax.plot([num(r["j2k_model_ms"]) for r in j2k], [num(r["target_db"]) for r in j2k], "k^",
                    label="JPEG 2000 bytes / rate + RTT + 20 ms")
            ax.set_xscale("log")
            ax.set_xlabel("ms since the request")
            ax.set_ylabel("PSNR vs float render (dB)")
            ax.set_title(f"{c[0]} {c[1]}², {kbps:.0f} kbit/s, {num(curve[0]['rtt_ms']):.0f} ms round trip",
                         fontsize=10)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out_dir, chart)


def plot_all(out_dir="docs/results"):
    global PREFIX
    # scripts/bench.sh runs fwvr-bandwidth-bench with --csv <dir>/bandwidth_;
    # unprefixed files are from a run by hand with --csv <dir>/.
    if os.path.exists(os.path.join(out_dir, "bandwidth_links_stages.csv")):
        PREFIX = "bandwidth_"
    for f in (plot_link_stages, plot_table1, plot_rd, plot_interaction, plot_peers, plot_ttq):
        f(out_dir)
    # The MR and the iguana, a run of their own (docs/results.md, "Coded
    # stream over a slow link": --dataset mr --dataset iguana).
    plot_ttq(out_dir, "bandwidth_mr_iguana_", "ttq_mr_iguana")


if __name__ == "__main__":
    plot_all(sys.argv[1] if len(sys.argv) > 1 else "docs/results")
