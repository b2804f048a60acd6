#!/usr/bin/python3
"""Charts of the measured study (docs/results.md).

Reads the CSV files that scripts/bench.sh writes into a results folder
(default docs/results) and draws every chart as PNG and SVG next to them,
plus summary.txt: the numbers docs/results.md quotes (frontier, errors per
kernel, time ratios, the J curve, quantisation), computed from the same CSV.

One function per chart, each reading its own CSV and skipping quietly (with
a notice) when that CSV is missing; CHARTS lists them in order. A study that
adds charts adds functions to CHARTS (or, like scripts/plot_links.py, a
module with plot_all(folder), which is called at the end when present).
Needs matplotlib (Debian python3-matplotlib), Agg backend.

Usage: scripts/plot_results.py [RESULTS_DIR]
"""

import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

OUT = "docs/results"
SUMMARY = []  # lines of summary.txt

# The paper's two recommended settings (section II-D).
PAPER_SETTINGS = [("cubic", 0.2), ("linear", 1.0)]


# ------------------------------------------------------------------ helpers
def path(name):
    return os.path.join(OUT, name)


def read_csv(name):
    p = path(name)
    if not os.path.exists(p):
        print(f"plot_results: {name} missing, its chart is skipped")
        return None
    with open(p, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in list(r.items()):
            try:
                r[k] = float(v)
            except (TypeError, ValueError):
                pass
    return rows


def save(fig, name):
    fig.tight_layout()
    fig.savefig(path(name + ".png"), dpi=90)
    fig.savefig(path(name + ".svg"))
    plt.close(fig)
    print(f"plot_results: wrote {name}.png/.svg")


def note(line=""):
    SUMMARY.append(line)


def family(kernel):
    base = kernel.replace("+pre", "").replace("-pre", "")
    if base.startswith("kb"):
        return "kb"
    if base.startswith("es"):
        return "es"
    return base


COLOURS = {"nearest": "tab:gray", "linear": "tab:blue", "cubic": "tab:red", "bspline": "tab:purple",
           "kb": "tab:green", "es": "tab:orange"}
PAD_MARKERS = {0.0: "v", 0.2: "o", 0.5: "s", 1.0: "D"}


def pareto(points):
    """Points (x, y, ...) on the lower-left frontier (min x, min y)."""
    front = []
    for p in sorted(points, key=lambda p: (p[0], p[1])):
        if not front or p[1] < front[-1][1]:
            front.append(p)
    return front


# ------------------------------------------------------------------ accuracy
def render_rows(rows, n, storage="float", direction="oblique"):
    return [r for r in rows if r["section"] == "render" and r["N"] == n and r["storage"] == storage
            and r["direction"] == direction]


def chart_error_vs_time():
    rows = read_csv("accuracy.csv")
    if not rows:
        return
    sizes = sorted({r["N"] for r in rows if r["section"] == "render"})
    for n in sizes:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
        for ax, col, title in [(axes[0], "nrmse_obj_dtft", "interpolation error (vs DTFT of the voxels)"),
                               (axes[1], "nrmse_obj_smooth", "vs smoothed phantom's exact projection")]:
            sel = render_rows(rows, n)
            pts = [(r["ratio_c2r"], max(r[col], 1e-8), r) for r in sel]
            for x, y, r in pts:
                ax.scatter(x, y, c=COLOURS[family(r["kernel"])], marker=PAD_MARKERS.get(r["pad"], "x"),
                           s=28, alpha=0.8, edgecolors="none" if not r["premultiplied"] else "k", linewidths=0.6)
            front = pareto(pts)
            ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=1, label="Pareto frontier")
            for k, pad in PAPER_SETTINGS:
                for x, y, r in pts:
                    if r["kernel"] == k and abs(r["pad"] - pad) < 1e-9:
                        ax.scatter(x, y, s=180, facecolors="none", edgecolors="k", linewidths=1.5)
                        ax.annotate(f"{k}@{int(pad * 100)}%", (x, y), textcoords="offset points", xytext=(6, 6),
                                    fontsize=8)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("time per view / bare c2r of the same M (same run)")
            ax.set_ylabel("NRMSE over the object")
            ax.set_title(f"{title}\n{int(n)}^3 -> {int(n)}^2, oblique view, float spectrum", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
        handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=f) for f, c in COLOURS.items()]
        handles += [plt.Line2D([], [], ls="", marker=m, color="k", mfc="none", label=f"pad {p}")
                    for p, m in PAD_MARKERS.items()]
        handles.append(plt.Line2D([], [], ls="", marker="o", mfc="w", mec="k", label="black edge: premultiplied"))
        axes[1].legend(handles=handles, fontsize=7, loc="lower left", ncol=2)
        save(fig, f"accuracy_error_vs_time_{int(n)}")
        summarise_frontier(render_rows(rows, n), n)


def summarise_frontier(sel, n):
    n = int(n)
    note(f"== frontier, {n}^3 -> {n}^2, oblique view, float (accuracy.csv)")
    for col in ["nrmse_obj_dtft", "nrmse_obj_smooth", "nrmse_obj"]:
        cubic = [r for r in sel if r["kernel"] == "cubic" and abs(r["pad"] - 0.2) < 1e-9]
        if not cubic:
            continue
        t_cubic = cubic[0]["ratio_c2r"]
        within = [r for r in sel if r["ratio_c2r"] <= t_cubic]
        best = min(within, key=lambda r: r[col])
        note(f"{col}: cubic@0.2 time ratio {t_cubic:.1f}, error {cubic[0][col]:.3e}; best error at <= that time: "
             f"{best['kernel']}@{best['pad']} {best[col]:.3e} (ratio {best['ratio_c2r']:.1f})")
        good = [r for r in sel if r[col] <= 1e-3]
        if good:
            fast = min(good, key=lambda r: r["ratio_c2r"])
            note(f"{col}: best time at error <= 1e-3: {fast['kernel']}@{fast['pad']} ratio "
                 f"{fast['ratio_c2r']:.1f} ({fast['ms_view']:.2f} ms), error {fast[col]:.3e}")
        else:
            note(f"{col}: no configuration reaches 1e-3")
        front = pareto([(r["ratio_c2r"], r[col], r) for r in sel])
        note(f"{col}: frontier " + ", ".join(f"{p[2]['kernel']}@{p[2]['pad']}({p[0]:.1f}x, {p[1]:.2e})"
                                             for p in front))
        # Robustness check on a shared machine: the same frontier from the
        # fastest repeat instead of the median.
        front = pareto([(r["ms_view_min"] / r["ms_c2r"], r[col], r) for r in sel])
        note(f"{col}: frontier by fastest repeat " + ", ".join(
            f"{p[2]['kernel']}@{p[2]['pad']}({p[0]:.1f}x, {p[1]:.2e})" for p in front))
    note()


def chart_error_vs_memory():
    rows = read_csv("accuracy.csv")
    if not rows:
        return
    n = max(r["N"] for r in rows if r["section"] == "render")
    fig, ax = plt.subplots(figsize=(7, 4.6))
    for storage, marker in [("float", "o"), ("int16", "s"), ("half", "^")]:
        for r in render_rows(rows, n, storage):
            ax.scatter(r["bytes_held"] / 2 ** 20, max(r["nrmse_obj_dtft"], 1e-8), c=COLOURS[family(r["kernel"])],
                       marker=marker, s=24, alpha=0.75)
    handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=f) for f, c in COLOURS.items()]
    handles += [plt.Line2D([], [], ls="", marker=m, color="k", mfc="none", label=s)
                for s, m in [("float", "o"), ("int16", "s"), ("half", "^")]]
    ax.legend(handles=handles, fontsize=7, ncol=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("spectrum held (MiB)")
    ax.set_ylabel("NRMSE over the object vs DTFT of the voxels")
    ax.set_title(f"error against memory, {int(n)}^3, oblique view (pads 0 / 0.2 / 0.5 / 1.0 left to right)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "accuracy_error_vs_memory")


def chart_oracle():
    rows = read_csv("accuracy.csv")
    if not rows:
        return
    sel = [r for r in rows if r["section"] == "oracle" and r["direction"] == "oblique"]
    kernels = list(dict.fromkeys(r["kernel"] for r in sel))
    pads = sorted({r["pad"] for r in sel})
    fig, ax = plt.subplots(figsize=(9, 4.2))
    width = 0.8 / len(pads)
    for i, pad in enumerate(pads):
        vals = [next((r["nrmse_all"] for r in sel if r["kernel"] == k and r["pad"] == pad), float("nan"))
                for k in kernels]
        ax.bar([j + i * width for j in range(len(kernels))], vals, width, label=f"pad {pad}")
    ax.set_xticks([j + 0.4 - width / 2 for j in range(len(kernels))])
    ax.set_xticklabels(kernels, rotation=60, fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("slice NRMSE vs direct DFT")
    ax.set_title("interpolation error alone: 32^3 phantom, oblique slice against the direct DFT", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    save(fig, "accuracy_oracle")


def summarise_accuracy():
    rows = read_csv("accuracy.csv")
    if not rows:
        return
    sizes = sorted({r["N"] for r in rows if r["section"] == "render"})
    for n in map(int, sizes):
        note(f"== NRMSE over the object per kernel, {n}^3, float, oblique (axis in brackets) (accuracy.csv)")
        note("kernel      pad | vs analytic        | vs smoothed        | vs DTFT            | view/c2r")
        sel = [r for r in rows if r["section"] == "render" and r["N"] == n and r["storage"] == "float"]
        for k in dict.fromkeys(r["kernel"] for r in sel):
            for pad in (0.2, 1.0):
                ob = [r for r in sel if r["kernel"] == k and r["pad"] == pad and r["direction"] == "oblique"]
                ax = [r for r in sel if r["kernel"] == k and r["pad"] == pad and r["direction"] == "axis"]
                if not ob or not ax:
                    continue
                o, a = ob[0], ax[0]
                note(f"{k:11s} {pad:3.1f} | {o['nrmse_obj']:.2e} ({a['nrmse_obj']:.2e}) | "
                     f"{o['nrmse_obj_smooth']:.2e} ({a['nrmse_obj_smooth']:.2e}) | "
                     f"{o['nrmse_obj_dtft']:.2e} ({a['nrmse_obj_dtft']:.2e}) | {o['ratio_c2r']:.1f} ({a['ratio_c2r']:.1f})"
                     f"  c2r {o['ms_c2r']:.3f} ms")
        note()
        note(f"== storage, {n}^3, oblique (accuracy.csv): NRMSE vs DTFT, bytes")
        for k in ["linear", "cubic", "bspline", "kb6", "es6"]:
            for pad in (0.2, 1.0):
                line = []
                for st in ["float", "int16", "half"]:
                    r = [x for x in rows if x["section"] == "render" and x["N"] == n and x["storage"] == st
                         and x["kernel"] == k and x["pad"] == pad and x["direction"] == "oblique"]
                    if r:
                        line.append(f"{st} {r[0]['nrmse_obj_dtft']:.2e} {r[0]['bytes_held'] / 2 ** 20:.0f} MiB "
                                    f"pre {r[0]['pre_ms']:.0f} ms")
                if line:
                    note(f"{k}@{pad}: " + "; ".join(line))
        note()


# ------------------------------------------------------------------ figures 3/4/8/9
def chart_fig3_grid():
    names = [("fig3_analytic", "analytic"), ("fig3_linear_pad20", "(a) linear, 20 %"),
             ("fig3_linear_pad100", "(b) linear, 100 %"), ("fig3_cubic_pad20", "(c) cubic, 20 %"),
             ("fig3_cubic_pad100", "(d) cubic, 100 %")]
    if not all(os.path.exists(path(n + ".png")) for n, _ in names):
        print("plot_results: fig3 images missing, grid skipped")
        return
    fig, axes = plt.subplots(2, 5, figsize=(13, 5.6))
    for row, suffix, label in [(0, "", "window [0, max]"), (1, "_ghosts", "window [0, 4 % of max]")]:
        for ax, (n, title) in zip(axes[row], names):
            ax.imshow(mpimg.imread(path(n + suffix + ".png")), cmap="gray", vmin=0, vmax=1)
            ax.set_title(f"{title}\n{label}", fontsize=8)
            ax.axis("off")
    save(fig, "fig3_grid")


def chart_fig4_profiles():
    rows = read_csv("figures_profile.csv")
    if not rows:
        return
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    panels = [("linear", "(a) linear"), ("linear+pre", "(b) linear, premultiplied"), ("cubic", "(c) cubic"),
              ("cubic+pre", "(d) cubic, premultiplied")]
    x = [r["row"] for r in rows]
    for ax, (k, title) in zip(axes.flat, panels):
        ax.plot(x, [r["analytic"] for r in rows], "k-", lw=1.2, label="analytic")
        ax.plot(x, [r["smoothed"] for r in rows], "-", color="0.6", lw=0.8, label="smoothed phantom")
        for pad, style in [("0.2", "r-"), ("1.0", "b--")]:
            col = f"{k}@{pad}"
            if col in rows[0]:
                ax.plot(x, [r[col] for r in rows], style, lw=0.9, label=f"FVR pad {pad}")
        ax.set_title(title + f" (column {int(rows[0]['column'])})", fontsize=9)
        ax.set_ylabel("line integral")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("image row")
    save(fig, "fig4_profiles")
    # Dishing and ghosts along the profile, as numbers for the summary.
    note("== Fig. 4 profile (figures_profile.csv): mean FVR / analytic over rows where analytic > 50 % of its max")
    amax = max(r["analytic"] for r in rows)
    inside = [r for r in rows if r["analytic"] > 0.5 * amax]
    for col in [c for c in rows[0] if "@" in c]:
        ratio = sum(r[col] / r["analytic"] for r in inside) / len(inside)
        outside = [abs(r[col]) for r in rows if r["smoothed"] == 0]
        note(f"{col}: mean ratio {ratio:.4f}; largest |value| where the smoothed projection is 0: "
             f"{max(outside) / amax if outside else 0:.2e} of max")
    note()


def chart_fig89_stages():
    for fig_name, wavelet in [("fig8", "haar"), ("fig9", "spline2")]:
        stages = sorted(f for f in os.listdir(OUT) if f.startswith(f"{fig_name}_{wavelet}_stage") and f.endswith(".png"))
        if not stages:
            print(f"plot_results: {fig_name} stages missing, strip skipped")
            continue
        fig, axes = plt.subplots(1, len(stages), figsize=(3 * len(stages), 3.3))
        for i, (ax, f) in enumerate(zip(axes, stages)):
            ax.imshow(mpimg.imread(path(f)), cmap="gray", vmin=0, vmax=1)
            ax.set_title(f"{wavelet}: stage {i}" + (" (A_J only)" if i == 0 else ""), fontsize=9)
            ax.axis("off")
        save(fig, f"{fig_name}_strip")
    rows = read_csv("figures_stages.csv")
    if rows:
        note("== Figs. 8/9 stages (figures_stages.csv)")
        for r in rows:
            note(f"{r['wavelet']} J={int(r['J'])} stage {int(r['stage'])}: bytes {int(r['bytes'])}, "
                 f"NRMSE vs final {r['nrmse_vs_final']:.3e}, vs analytic {r['nrmse_vs_analytic']:.3e}")
        note()


# ------------------------------------------------------------------ stability
def chart_aliasing():
    rows = read_csv("stability_aliasing.csv")
    if not rows:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3), sharey=True)
    for ax, d in zip(axes, ["axis", "oblique"]):
        sel = [r for r in rows if r["direction"] == d]
        for k in dict.fromkeys(r["kernel"] for r in sel):
            pts = sorted((r["pad"], max(r["ghost_fraction"], 1e-9)) for r in sel if r["kernel"] == k)
            ax.plot(*zip(*pts), marker="o", ms=3, color=COLOURS[family(k)], ls="--" if "pre" in k else "-", label=k)
        ax.set_yscale("log")
        ax.set_xlabel("zero padding")
        ax.set_title(f"ghost energy outside the object, {d} view (128^3 head)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("fraction of image energy where the exact projection is 0")
    axes[1].legend(fontsize=7, ncol=2)
    save(fig, "stability_aliasing")
    note("== ghost energy (stability_aliasing.csv), oblique view")
    for k in dict.fromkeys(r["kernel"] for r in rows):
        vals = [f"pad {r['pad']}: {r['ghost_fraction']:.2e}" for r in rows if r["kernel"] == k and r["direction"] == "oblique"]
        note(f"{k}: " + ", ".join(vals))
    note()


def chart_default_method():
    """Peak ghost per kernel at the default padding against per-view cost
    (default_method.csv): the measurement behind the default kernel."""
    rows = read_csv("default_method.csv")
    if not rows:
        return
    kernels = list(dict.fromkeys(r["kernel"] for r in rows))
    worst = {k: max(r["ghost_peak_all"] for r in rows if r["kernel"] == k) for k in kernels}
    cost = {k: next(r["view_over_c2r"] for r in rows if r["kernel"] == k) for k in kernels}
    cost_from = "default_method.csv"
    # The accuracy bench's per-view cost of the same view class (256^3 ->
    # 256^2, oblique, pad 0.2, float), when present: its run is the quoted,
    # quieter one (the study's own cost column carries the load of its run).
    acc = read_csv("accuracy.csv") or []
    acc_cost = {r["kernel"]: r["ratio_c2r"] for r in acc
                if r["section"] == "render" and r["N"] == 256 and r["direction"] == "oblique"
                and r["pad"] == 0.2 and r["storage"] == "float"
                and bool(r["premultiplied"]) == r["kernel"].startswith(("kb", "es"))}
    if all(k in acc_cost for k in kernels):
        cost, cost_from = {k: acc_cost[k] for k in kernels}, "accuracy.csv"
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    ax = axes[0]
    geos = list(dict.fromkeys((r["geometry"], r["direction"]) for r in rows))
    width = 0.8 / len(geos)
    for g, (geo, d) in enumerate(geos):
        vals = [next(r["ghost_peak_all"] for r in rows if r["kernel"] == k and r["geometry"] == geo
                     and r["direction"] == d) for k in kernels]
        ax.bar([i + (g - len(geos) / 2 + 0.5) * width for i in range(len(kernels))], vals, width,
               label=f"{geo} ({'M = N' if geo == 'fit' else 'M = 2N'}), {d}")
    ax.axhline(1e-3, color="k", ls="--", lw=1, label="0.1 % of the maximum")
    ax.set_yscale("log")
    ax.set_xticks(range(len(kernels)))
    ax.set_xticklabels(kernels, fontsize=8)
    ax.set_ylabel("peak |image - DTFT| / max")
    ax.set_title("peak ghost at 20 % padding, 128^3 head", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    ax = axes[1]
    for k in kernels:
        ax.scatter(cost[k], worst[k], color=COLOURS[family(k)], s=25)
        ax.annotate(k, (cost[k], worst[k]), fontsize=8, xytext=(3, 3), textcoords="offset points")
    ax.axhline(1e-3, color="k", ls="--", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel(f"per-view time / bare c2r (256^3 -> 256^2, one thread; {cost_from})")
    ax.set_ylabel("worst peak ghost over the four views")
    ax.set_title("the default: cheapest kernel below the line", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "default_method")
    note(f"== default method (default_method.csv): worst peak ghost; per-view cost / c2r from {cost_from}")
    for k in kernels:
        note(f"{k}: peak ghost {worst[k]:.2e}, view/c2r {cost[k]:.1f}")
    clean = [k for k in kernels if worst[k] < 1e-3]
    if clean:
        note(f"cheapest below 1e-3: {min(clean, key=lambda k: cost[k])}")
    note()


def chart_dishing():
    rows = read_csv("stability_dishing.csv")
    if not rows:
        return
    pads = [p for p in [0.0, 0.2, 1.0] if any(r["pad"] == p for r in rows)]
    fig, axes = plt.subplots(1, len(pads), figsize=(4.2 * len(pads), 4), sharey=True)
    for ax, pad in zip(axes, pads):
        sel = [r for r in rows if r["pad"] == pad]
        for k in dict.fromkeys(r["kernel"] for r in sel):
            pts = [(r["t"], r["ratio"], r["model"]) for r in sel if r["kernel"] == k]
            c = COLOURS[family(k)]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], color=c, lw=1, ls="--" if "pre" in k else "-", label=k)
            if "pre" not in k:
                ax.plot([p[0] for p in pts], [p[2] for p in pts], color=c, lw=0.6, ls=":")
        ax.set_title(f"uniform cube, pad {pad}: FVR / exact (dotted: khat w)", fontsize=9)
        ax.set_xlabel("t = position / padded length P")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("ratio")
    axes[-1].legend(fontsize=7)
    save(fig, "stability_dishing")
    note("== dishing (stability_dishing.csv): ratio at the cube edge (mean of the 3 outermost columns each side)")
    for pad in pads:
        for k in dict.fromkeys(r["kernel"] for r in rows):
            sel = sorted((r for r in rows if r["pad"] == pad and r["kernel"] == k), key=lambda r: r["column"])
            if len(sel) < 6:
                continue
            edge = sel[:3] + sel[-3:]
            note(f"pad {pad} {k}: edge ratio {sum(r['ratio'] for r in edge) / 6:.3f} "
                 f"(model {sum(r['model'] for r in edge) / 6:.3f}), centre {sel[len(sel) // 2]['ratio']:.4f}")
    note()


def chart_levels():
    rows = read_csv("stability_levels.csv")
    if not rows:
        return
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    colours = {"haar": "tab:blue", "spline2": "tab:red", "spline2_41": "tab:pink", "cdf97": "tab:green"}
    for ax, col, title in [(axes[0], "wrap_nrmse", "wrap error of the level-J approximation (head)"),
                           (axes[1], "wrap_nrmse_small", "same, head at half size (margin M/4)"),
                           (axes[2], "final_q_nrmse", "final image, int16 bands, vs slice image")]:
        for w, c in colours.items():
            sel = [r for r in rows if r["wavelet"] == w]
            if not sel:
                continue
            ax.plot([r["J"] for r in sel], [max(r[col], 1e-9) for r in sel], marker="o", ms=4, color=c, label=w)
            allowed = sel[0]["max_levels"]
            ax.axvline(allowed + 0.5, color=c, ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_xlabel("levels J")
        ax.set_title(title + "\n(dotted: engine refuses J to the right)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("NRMSE")
    axes[2].legend(fontsize=8)
    save(fig, "stability_levels")
    note("== J curve (stability_levels.csv), M = %d" % int(rows[0]["M"]))
    for r in rows:
        note(f"{r['wavelet']} J={int(r['J'])} refused={int(r['refused'])} wrap {r['wrap_nrmse']:.2e} "
             f"wrap_small {r['wrap_nrmse_small']:.2e} approx {r['approx_nrmse']:.2e} final {r['final_nrmse']:.1e} "
             f"final_q {r['final_q_nrmse']:.2e} engine_diff {r['engine_diff']:.1e}")
    note()


def chart_quantisation():
    bands = read_csv("stability_quant_bands.csv")
    storage = read_csv("stability_storage.csv")
    if not bands and not storage:
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    if bands:
        ax = axes[0]
        wavelets = list(dict.fromkeys(r["wavelet"] for r in bands))
        for i, w in enumerate(wavelets):
            sel = [r for r in bands if r["wavelet"] == w]
            labels = [f"{r['band']}{int(r['level'])}" for r in sel]
            ax.plot(range(len(sel)), [r["rel_rms"] for r in sel], marker="o", label=f"{w} rms / rms")
            ax.set_xticks(range(len(sel)))
            ax.set_xticklabels(labels, fontsize=7)
        ax.plot(range(len(sel)), [r["rel_max"] for r in sel], "k:", label="max err / max (all)")
        ax.set_yscale("log")
        ax.set_title("int16 error per band (J = 3 bands of the 256^2 head slice)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    if storage:
        ax = axes[1]
        groups = list(dict.fromkeys((r["volume"], r["kernel"], r["pad"], r["direction"]) for r in storage))
        for j, st in enumerate(["int16", "half"]):
            vals = [next((r["nrmse_all"] for r in storage if (r["volume"], r["kernel"], r["pad"], r["direction"]) == g
                          and r["storage"] == st), float("nan")) for g in groups]
            ax.bar([i + 0.4 * j for i in range(len(groups))], vals, 0.4, label=st)
        ax.set_xticks([i + 0.2 for i in range(len(groups))])
        ax.set_xticklabels([f"{g[0]}\n{g[1]}@{g[2]}\n{g[3]}" for g in groups], fontsize=6)
        ax.set_yscale("log")
        ax.set_ylabel("NRMSE of the image vs float storage")
        ax.set_title("spectrum storage: int16 (one scale) vs half", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", which="both", alpha=0.3)
    save(fig, "stability_quantisation")
    if bands:
        note("== int16 bands (stability_quant_bands.csv): rel rms range per wavelet")
        for w in dict.fromkeys(r["wavelet"] for r in bands):
            sel = [r["rel_rms"] for r in bands if r["wavelet"] == w]
            mx = [r["rel_max"] for r in bands if r["wavelet"] == w]
            note(f"{w}: rms/rms {min(sel):.2e} .. {max(sel):.2e}; max/max {min(mx):.2e} .. {max(mx):.2e}")
        note()
    if storage:
        note("== storage (stability_storage.csv)")
        for r in storage:
            note(f"{r['volume']} {r['direction']} {r['kernel']}@{r['pad']} {r['storage']}: NRMSE all "
                 f"{r['nrmse_all']:.2e} obj {r['nrmse_obj']:.2e} max {r['max_abs_rel']:.2e}; dynamic range "
                 f"{r['dynamic_range']:.0f}")
        note()


def chart_placement():
    rows = read_csv("stability_placement.csv")
    if not rows:
        return
    cases = list(dict.fromkeys(r["case"] for r in rows))
    dirs = list(dict.fromkeys(r["direction"] for r in rows))
    methods = list(dict.fromkeys((r["kernel"], r["pad"]) for r in rows))
    fig, axes = plt.subplots(1, len(methods), figsize=(5 * len(methods), 4.3), sharey=True)
    width = 0.8 / len(dirs)
    for ax, (k, pad) in zip(axes, methods):
        for j, d in enumerate(dirs):
            vals = [next((r["nrmse_obj"] for r in rows if r["case"] == c and r["direction"] == d and r["kernel"] == k
                          and r["pad"] == pad), float("nan")) for c in cases]
            ax.bar([i + j * width for i in range(len(cases))], vals, width, label=d)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(cases))])
        ax.set_xticklabels(cases, rotation=30, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"{k} @ pad {pad}: NRMSE over the object vs analytic", fontsize=9)
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    save(fig, "stability_placement")
    note("== placement (stability_placement.csv): NRMSE obj vs analytic [vs smoothed]")
    for r in rows:
        if r["direction"] in ("axis_x", "oblique", "near_z"):
            note(f"{r['case']} {r['dims']} {r['spacing']} {r['direction']} {r['kernel']}@{r['pad']}: "
                 f"{r['nrmse_obj']:.3e} [{r['nrmse_obj_smooth']:.3e}] ghosts {r['ghost_fraction']:.2e} "
                 f"sum {r['sum_rule_error']:.1e}")
    note()


# ------------------------------------------------------------------ other studies
def chart_scaling():
    rows = read_csv("scaling.csv")
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m in dict.fromkeys(r["method"] for r in rows):
        sel = sorted((r["N"], r["ms_per_view"]) for r in rows if r["method"] == m and r["M"] == r["N"]
                     and isinstance(r["ms_per_view"], float))
        if sel:
            ax.plot(*zip(*sel), marker="o", label=m)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("N (volume N^3, image N^2)")
    ax.set_ylabel("ms per view")
    ax.set_title("per-view cost against volume size (scaling.csv)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "scaling")


def chart_slice_taps():
    """ns per in-cell sample against taps W^3, per storage and gather, with
    the arithmetic floor: W^3 complex multiply-adds by a real weight are
    4 W^3 flops, at 32 flops per cycle (two 8-wide FMAs) and the clock of
    /proc/cpuinfo (2.1 GHz on the VM that measured)."""
    rows = read_csv("slice.csv")
    if not rows or "ns_per_cell_sample" not in rows[0]:
        return
    width = {"nearest": 1, "linear": 2, "cubic": 4, "bspline": 4, "kb4": 4, "kb6": 6, "kb8": 8, "es6": 6}
    sizes = sorted({r["N"] for r in rows if r["section"] == "slice" and r["N"] >= 256}) or \
        [max(r["N"] for r in rows if r["section"] == "slice")]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = {}
    for r in rows:
        if r["section"] != "slice" or r["N"] not in sizes or r["threads"] != 1 or r["kernel"] not in width:
            continue
        if r["kernel"] in ("bspline", "es6"):
            continue  # same widths as cubic / kb6
        if r["gather"] != "avx2" and r["N"] != sizes[0]:
            continue  # the portable reference at the first size only
        key = (int(r["N"]), r["storage"], r["gather"])
        series.setdefault(key, []).append((width[r["kernel"]] ** 3, r["ns_per_cell_sample"]))
    for (n, storage, gather), pts in sorted(series.items()):
        pts.sort()
        ax.plot(*zip(*pts), marker="o" if n == sizes[0] else "s", linestyle="-" if gather == "avx2" else "--",
                label=f"{n}^3 -> {2 * n}^2, {storage}, {gather}")
    taps = [1, 8, 64, 216, 512]
    ax.plot(taps, [4 * t / (32 * 2.1) for t in taps], color="k", linewidth=2, label="arithmetic floor (AVX2, 2.1 GHz)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("taps per sample W^3")
    ax.set_ylabel("ns per in-cell sample (1 thread)")
    ax.set_title("slice extraction, oblique view, pixel = voxel (slice.csv)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "slice_taps")


# ------------------------------------------------------------------ baselines (ray casting, wavelet splatting)
def fitted_exponent(pts):
    """Least-squares slope of log y on log x (as fitted_exponent in bench/scaling_bench.cpp)."""
    lx = [math.log(x) for x, _ in pts]
    ly = [math.log(y) for _, y in pts]
    n = len(pts)
    sx, sy = sum(lx), sum(ly)
    sxx = sum(x * x for x in lx)
    sxy = sum(x * y for x, y in zip(lx, ly))
    return (n * sxy - sx * sy) / (n * sxx - sx * sx)


def scaling_series(rows, method):
    """(N, row) of scaling.csv for one method, image N^2 (M = N), one thread (2-thread rows are
    unreliable when the VM is loaded)."""
    return sorted(((r["N"], r) for r in rows if r["method"] == method and r["M"] == r["N"] and r["threads"] == 1),
                  key=lambda p: p[0])


def splat_total(rows, method, wavelet, levels, dataset="phantom"):
    """(N, row) of the 'total' rows of splatting.csv."""
    return sorted(((r["N"], r) for r in rows if r["dataset"] == dataset and r["method"] == method
                   and r["wavelet"] == wavelet and r["levels"] == levels and r["stage"] == "total"),
                  key=lambda p: p[0])


def chart_scaling_baselines():
    scaling = read_csv("scaling.csv")
    splat = read_csv("splatting.csv")
    if not scaling and not splat:
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    ax = axes[0]
    fits = {}
    series = []  # (label, [(N, ms)], style kwargs)
    if scaling:
        for m, c in [("fvr_cubic", "tab:red"), ("raycast_trilinear", "tab:blue"), ("ifft", "0.55")]:
            pts = [(n, r["ms_per_view"]) for n, r in scaling_series(scaling, m)]
            if pts:
                series.append((m, "scaling run", pts, dict(color=c, marker="o", ls="-"), True))
    if splat:
        for w, c in [("haar", "tab:green"), ("spline2", "tab:purple")]:
            pts = [(n, r["ms"]) for n, r in splat_total(splat, "ws", w, 2)]
            if pts:
                series.append((f"WS {w} J=2", "splatting run", pts, dict(color=c, marker="s", ls="--"), False))
        pts = [(n, r["ms"]) for n, r in splat_total(splat, "fwvr", "haar", 2)]
        if pts:
            series.append(("FWVR haar J=2", "splatting run", pts, dict(color="tab:orange", marker="^", ls="--"),
                           False))
    for label, run, pts, kw, split in series:
        e = fitted_exponent(pts)
        fits[label] = e
        extra = ""
        big = [p for p in pts if p[0] >= 128]
        if split and len(big) >= 3 and len(big) < len(pts):  # no 2-point fits
            fits[label + " (N>=128)"] = fitted_exponent(big)
            extra = f", N^{fits[label + ' (N>=128)']:.2f} for N>=128"
        ax.plot(*zip(*pts), label=f"{label} [{run}]: N^{e:.2f}{extra}", lw=1.2, ms=4, **kw)
    # Reference slopes through the first point of FVR and of ray casting.
    ns = [64, 512]
    anchors = {s[0]: s[2][0] for s in series}
    if "fvr_cubic" in anchors:
        n0, y0 = anchors["fvr_cubic"]
        ax.plot(ns, [y0 * (n / n0) ** 2 * math.log(n) / math.log(n0) for n in ns], "k:", lw=1,
                label="reference N^2 log N (through fvr_cubic at 64)")
    if "raycast_trilinear" in anchors:
        n0, y0 = anchors["raycast_trilinear"]
        ax.plot(ns, [y0 * (n / n0) ** 3 for n in ns], "k-.", lw=1, label="reference N^3 (through ray casting at 64)")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("N (phantom N^3, image N^2)")
    ax.set_ylabel("ms per view, 1 thread (two runs: see legend)")
    ax.set_title("per-view cost against N: FVR, ray casting, wavelet splatting\n"
                 "solid: scaling.csv run, dashed: splatting.csv run", fontsize=9)
    ax.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1]
    if scaling:
        for m, c in [("fvr_cubic", "tab:red"), ("raycast_trilinear", "tab:blue")]:
            pts = [(n, r["ratio_to_ifft"]) for n, r in scaling_series(scaling, m)]
            ax.plot(*zip(*pts), color=c, marker="o", ms=4, label=f"{m} / bare c2r")
        fvr = dict(scaling_series(scaling, "fvr_cubic"))
        rc = dict(scaling_series(scaling, "raycast_trilinear"))
        pts = [(n, rc[n]["ms_per_view"] / fvr[n]["ms_per_view"]) for n in sorted(fvr) if n in rc]
        ax.plot(*zip(*pts), color="k", marker="D", ms=4, ls="--", label="ray casting / fvr_cubic")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("N (phantom N^3, image N^2)")
    ax.set_ylabel("time ratio, same run")
    ax.set_title("ratios within the scaling run (1 thread); unit: FFTW's bare c2r of N^2\n"
                 "(splatting.csv has no c2r row: its WS/FWVR ratios are in splatting.png)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "baselines_scaling")

    note("== per-view cost against N, 1 thread, image N^2 (scaling.csv; WS/FWVR from splatting.csv, phantom)")
    for k, e in fits.items():
        note(f"fitted exponent {k}: ms ~ N^{e:.2f}")
    note(f"N^2 log N local exponent 2 + 1/ln N: {2 + 1 / math.log(64):.2f} at 64, {2 + 1 / math.log(256):.2f} at 256, "
         f"{2 + 1 / math.log(512):.2f} at 512")
    if scaling:
        fvr = scaling_series(scaling, "fvr_cubic")
        for (n0, a), (n1, b) in zip(fvr, fvr[1:]):
            note(f"fvr_cubic {int(n0)}->{int(n1)}: local exponent {math.log(b['ms_per_view'] / a['ms_per_view']) / math.log(n1 / n0):.2f}, "
                 f"ms {a['ms_per_view']:.4g} -> {b['ms_per_view']:.4g}, spectrum {a['bytes_held'] / 1e6:.1f} -> "
                 f"{b['bytes_held'] / 1e6:.1f} MB, ratio_to_ifft {a['ratio_to_ifft']:.1f} -> {b['ratio_to_ifft']:.1f}")
        small = [(n, r["ms_per_view"]) for n, r in fvr if n <= 192]
        big = [(n, r["ms_per_view"]) for n, r in fvr if n >= 256]
        if len(small) >= 2:
            note(f"fvr_cubic fitted exponent N <= 192: {fitted_exponent(small):.2f}")
        if len(big) >= 2:
            note(f"fvr_cubic fitted exponent N >= 256: {fitted_exponent(big):.2f}")
        ifft = [(n, r["ms_per_view"]) for n, r in scaling_series(scaling, "ifft")]
        note(f"ifft fitted exponent: {fitted_exponent(ifft):.2f}")
        rc = dict(scaling_series(scaling, "raycast_trilinear"))
        for n, f in fvr:
            if n in rc:
                r = rc[n]
                smooth_f = f"{f['nrmse_smoothed']:.4f}" if isinstance(f["nrmse_smoothed"], float) else "-"
                smooth_r = f"{r['nrmse_smoothed']:.4f}" if isinstance(r["nrmse_smoothed"], float) else "-"
                note(f"N={int(n)}: ray casting / fvr_cubic {r['ms_per_view'] / f['ms_per_view']:.0f}x "
                     f"({r['ms_per_view']:.1f} / {f['ms_per_view']:.3f} ms; ratio_to_ifft {r['ratio_to_ifft']:.0f} / "
                     f"{f['ratio_to_ifft']:.1f}); NRMSE vs analytic fvr {f['nrmse_analytic']:.4f} ray {r['nrmse_analytic']:.4f}; "
                     f"vs smoothed fvr {smooth_f} ray {smooth_r}; bytes fvr {f['bytes_held'] / 1e6:.0f} MB ray "
                     f"{r['bytes_held'] / 1e6:.0f} MB")
        up = [r for r in scaling if r["M"] != r["N"] and r["threads"] == 1]
        for r in up:
            note(f"N={int(r['N'])} M={int(r['M'])} pixel {r['pixel']}: {r['method']} {r['ms_per_view']:.4g} ms, "
                 f"ratio_to_ifft {r['ratio_to_ifft']:.1f}, NRMSE analytic {r['nrmse_analytic'] if r['nrmse_analytic'] != '' else '-'}")
    note()


SPLAT_CASES = [("haar", 2), ("haar", 3), ("spline2", 2), ("spline2", 3)]
SPLAT_COLOURS = {("haar", 2): "tab:green", ("haar", 3): "yellowgreen", ("spline2", 2): "tab:purple",
                 ("spline2", 3): "plum"}


def chart_splatting():
    rows = read_csv("splatting.csv")
    if not rows:
        return
    groups = list(dict.fromkeys((r["dataset"], r["N"]) for r in rows))
    labels = [f"{d}\n{int(n)}" + ("^3" if d == "phantom" else " (max dim)") for d, n in groups]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    width = 0.8 / len(SPLAT_CASES)

    def total(d, n, w, J, method):
        return next((r for r in rows if r["dataset"] == d and r["N"] == n and r["wavelet"] == w and r["levels"] == J
                     and r["method"] == method and r["stage"] == "total"), None)

    for i, (w, J) in enumerate(SPLAT_CASES):
        ratios, counts = [], []
        for d, n in groups:
            ws = total(d, n, w, J, "ws")
            ratios.append(ws["ratio_ws_over_fwvr"] if ws and isinstance(ws["ratio_ws_over_fwvr"], float)
                          else float("nan"))
            counts.append(ws["nonzero_coefficients"] if ws else float("nan"))
        xs = [j + i * width for j in range(len(groups))]
        axes[0].bar(xs, ratios, width, color=SPLAT_COLOURS[(w, J)], label=f"{w} J={J}")
        for x, v in zip(xs, ratios):
            if math.isnan(v):
                axes[0].text(x, 1.1, "FWVR refuses J", ha="center", va="bottom", fontsize=6, rotation=90)
            else:
                axes[0].text(x, v * 1.05, f"{v:.0f}", ha="center", va="bottom", fontsize=6)
        axes[1].bar(xs, counts, width, color=SPLAT_COLOURS[(w, J)], label=f"{w} J={J}")
    for j, (d, n) in enumerate(groups):
        if d == "phantom":
            axes[1].hlines(n ** 3, j - width / 2, j + 0.8 - width / 2, colors="k", linestyles=":", lw=1.2,
                           label="N^3 voxels (phantom)" if j == 0 else None)
    for ax in axes:
        ax.set_xticks([j + 0.4 - width / 2 for j in range(len(groups))])
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_yscale("log")
        ax.grid(True, axis="y", which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    axes[0].set_ylim(0.7, 1.2e4)
    axes[1].set_ylim(top=2e8)
    axes[0].axhline(1, color="k", lw=0.8)
    axes[0].set_ylabel("WS time / FWVR time per view (totals, same run)")
    axes[0].set_title("the paper's Tables III/IV as ratios: wavelet splatting over FWVR\n"
                      "1 thread, median of 3 views, image M^2 (M = N rounded to 2^J)", fontsize=9)
    axes[1].set_ylabel("non-zero coefficients WS splats (all levels)")
    axes[1].set_title("data dependence of WS: stored (non-zero) coefficients", fontsize=9)
    save(fig, "splatting")

    note("== wavelet splatting vs FWVR (splatting.csv), totals per view, 1 thread")
    for d, n in groups:
        for w, J in SPLAT_CASES:
            ws, fw = total(d, n, w, J, "ws"), total(d, n, w, J, "fwvr")
            if not ws:
                continue
            ratio = f"{ws['ratio_ws_over_fwvr']:.1f}x" if isinstance(ws["ratio_ws_over_fwvr"], float) else "FWVR refuses"
            fws = f"{fw['ms']:.3f} ms" if fw else "-"
            dens = f" ({ws['nonzero_coefficients'] / n ** 3 * 100:.1f} % of N^3)" if d == "phantom" else ""
            err = f"NRMSE ws {ws['nrmse_vs_reference']:.5f}" + (
                f" fwvr {fw['nrmse_vs_reference']:.5f}" if fw and isinstance(fw["nrmse_vs_reference"], float) else "")
            note(f"{d} {int(n)} {w} J={J}: WS {ws['ms']:.1f} ms, FWVR {fws}, WS/FWVR {ratio}; non-zero "
                 f"{int(ws['nonzero_coefficients'])}{dens}; {err}")
    for w, J in SPLAT_CASES:
        pts = [(n, r["nonzero_coefficients"]) for n, r in splat_total(rows, "ws", w, J)]
        if len(pts) >= 2:
            steps = ", ".join(f"{int(a[0])}->{int(b[0])} x{b[1] / a[1]:.2f}" for a, b in zip(pts, pts[1:]))
            note(f"phantom non-zero coefficients {w} J={J}: exponent {fitted_exponent(pts):.2f} ({steps})")
        pts = [(n, r["ms"]) for n, r in splat_total(rows, "ws", w, J)]
        if len(pts) >= 2:
            note(f"phantom WS ms {w} J={J}: exponent {fitted_exponent(pts):.2f}")
    for w, J in SPLAT_CASES:
        ph = total("phantom", 256, w, J, "ws")
        for d in ("ct_head", "mr_t1"):
            o = next((r for r in rows if r["dataset"] == d and r["wavelet"] == w and r["levels"] == J
                      and r["method"] == "ws" and r["stage"] == "total"), None)
            if ph and o:
                note(f"{w} J={J}: non-zero {d} / phantom 256: {o['nonzero_coefficients'] / ph['nonzero_coefficients']:.2f}, "
                     f"WS ms {d} / phantom 256: {o['ms'] / ph['ms']:.2f}")
    # Per-stage split of the WS time (where the time goes).
    for d, n in groups:
        for w, J in SPLAT_CASES:
            st = [r for r in rows if r["dataset"] == d and r["N"] == n and r["wavelet"] == w and r["levels"] == J
                  and r["method"] == "ws" and r["stage"] != "total"]
            tot = total(d, n, w, J, "ws")
            if st and tot and n == 256:
                note(f"{d} {int(n)} {w} J={J} WS stages: " + ", ".join(
                    f"{r['stage']} {r['ms']:.1f} ms ({100 * r['ms'] / tot['ms']:.0f} %)" for r in st))
    note()


def chart_tolerance():
    """fwvr-tolerance-bench (tolerance.csv): the tolerance rule of
    server/method_choice.h, predicted against achieved NRMSE for every
    tolerance and volume, and the chosen method's per-view time against the
    cheapest measured grid point that meets the tolerance (same run)."""
    rows = read_csv("tolerance.csv")
    if not rows:
        return
    tol = [r for r in rows if r["section"] == "tolerance"]
    chosen = [r for r in tol if not str(r["note"]).startswith("refused")]
    volumes = sorted({r["volume"] for r in tol})
    markers = dict(zip(volumes, "osD^vP*X"))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    for v in volumes:
        pts = [r for r in chosen if r["volume"] == v]
        ax1.scatter([r["tolerance"] for r in pts], [r["achieved"] for r in pts], marker=markers[v], s=28,
                    label=f"{v}: achieved", zorder=3)
        ax1.scatter([r["tolerance"] for r in pts], [r["predicted"] for r in pts], marker=markers[v], s=28,
                    facecolors="none", edgecolors="k", linewidths=0.6, zorder=2)
        ax2.scatter([r["tolerance"] for r in pts if r["cost_ratio"] > 0],
                    [r["cost_ratio"] for r in pts if r["cost_ratio"] > 0], marker=markers[v], s=28, label=v)
    lo = min(r["tolerance"] for r in tol) / 3
    hi = max(r["tolerance"] for r in tol) * 3
    ax1.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="= tolerance")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_xlabel("tolerance eps")
    ax1.set_ylabel("NRMSE over the object (filled: achieved, open: predicted)")
    ax1.legend(fontsize=7)
    ax1.set_title("predicted and achieved error of the chosen method", fontsize=9)
    ax2.axhline(1.5, color="r", ls="--", lw=0.8, label="1.5x")
    ax2.axhline(1.0, color="k", lw=0.5)
    ax2.set_xscale("log")
    ax2.set_xlabel("tolerance eps")
    ax2.set_ylabel("ms per view: chosen / cheapest measured meeting eps")
    ax2.legend(fontsize=7)
    ax2.set_title("cost of the choice against the measured frontier", fontsize=9)
    save(fig, "tolerance")
    note("== tolerance rule (tolerance.csv): eps, method, predicted, achieved, ms/view, frontier, ratio")
    for r in tol:
        if str(r["note"]).startswith("refused"):
            note(f"{r['volume']} eps {r['tolerance']:.0e}: {r['note']}")
        else:
            note(f"{r['volume']} eps {r['tolerance']:.0e}: {r['kernel']} @ {r['pad']:.2f} {r['storage']} "
                 f"predicted {r['predicted']:.2e} achieved {r['achieved']:.2e} {r['ms_view']:.3f} ms "
                 f"(c2r {r['ms_c2r']:.3f}); frontier {r['frontier']} {r['frontier_ms']:.3f} ms, "
                 f"ratio {r['cost_ratio']:.2f}")
    for r in rows:
        if r["section"] == "calibration":
            note(f"calibration {r['family']}: largest achieved / model {r['predicted']:.4f} ({r['note']})")
        if r["section"] == "cost_fit":
            note(f"cost fit: {r['note']}")
        if r["section"] == "default":
            note(f"default {r['volume']}: {r['kernel']} @ {r['pad']:.2f} {r['storage']} predicted "
                 f"{r['predicted']:.2e} achieved {r['achieved']:.2e}")
    note()


CHARTS = [chart_error_vs_time, chart_error_vs_memory, chart_oracle, summarise_accuracy, chart_fig3_grid,
          chart_fig4_profiles, chart_fig89_stages, chart_aliasing, chart_default_method, chart_dishing, chart_levels,
          chart_quantisation, chart_placement, chart_scaling, chart_slice_taps, chart_scaling_baselines,
          chart_splatting, chart_tolerance]


def main():
    global OUT
    if len(sys.argv) > 1:
        OUT = sys.argv[1]
    for chart in CHARTS:
        try:
            chart()
        except Exception as e:  # one broken CSV must not cost the other charts
            print(f"plot_results: {chart.__name__} failed: {e!r}")
    with open(path("summary.txt"), "w") as f:
        f.write("\n".join(SUMMARY) + "\n")
    print(f"plot_results: wrote summary.txt")
    # Charts of the slow-link study, when its module is present.
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    try:
        import plot_links
    except ImportError:
        return
    try:
        plot_links.plot_all(OUT)
    except Exception as e:
        print(f"plot_results: plot_links.plot_all failed: {e!r}")


if __name__ == "__main__":
    main()
