#!/usr/bin/env bash
# Re-renders the README's pictures with the programs' defaults (es6 @ 20 %,
# the fit, patient orientation): docs/images/cthead.png (the CT head of
# ../shared/data, the README's oblique example: upright, superior up) and
# docs/images/phantom_stages.png (the 128^3 phantom from the front, J = 3,
# four prefixes of the default coded stream: the first packet, two doubling
# prefixes, the whole stream, each titled with its bytes and the encoder's
# PSNR estimate), and prints the NRMSE of the phantom's default picture
# against its analytic projection.
# Usage: scripts/readme_images.sh [BUILD_DIR]   (default build)
set -euo pipefail
cd "$(dirname "$0")/.."
B=${1:-build}
R=$B/render/fwvr-render
DATA=${FWVR_DATA_DIR:-../shared/data}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p docs/images
if [ -f "$DATA/cthead_stanford/CThead.nhdr" ]; then
  $R --volume "$DATA/cthead_stanford/CThead.nhdr" --direction 1,1,0.3 -o docs/images/cthead.png
else
  echo "(no $DATA: docs/images/cthead.png left as it is)"
fi
$R --phantom 128 --levels 3 --stages --measure -o "$tmp/phantom.pfm" > "$tmp/stages.txt"
$R --phantom 128 --analytic -o "$tmp/exact.pfm"
/usr/bin/python3 - "$tmp" <<'PY'
import re
import sys
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

def pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4").reshape(h, w)
    return np.flipud(data)  # PFM stores the bottom row first

tmp = sys.argv[1]
# "  stage k  level l, B bytes, estimated P dB" lines of --measure
info = [(int(b), float(p)) for b, p in
        re.findall(r"stage \d+ +level \d+, (\d+) bytes, estimated ([0-9.]+) dB", open(f"{tmp}/stages.txt").read())]
pick = sorted({0, len(info) // 3, 2 * len(info) // 3, len(info) - 1})
stages = [pfm(f"{tmp}/phantom_stage{k}.pfm") for k in pick]
exact = pfm(f"{tmp}/exact.pfm")
final = pfm(f"{tmp}/phantom.pfm")
nrmse = np.sqrt(np.mean((final - exact) ** 2)) / (exact.max() - exact.min())
print(f"phantom 128^3, default view and method, J = 3 whole coded stream: NRMSE {nrmse:.3e} against the analytic projection")
titles = [f"{info[k][0]:,} B, {info[k][1]:.0f} dB" for k in pick]
fig, axes = plt.subplots(1, len(stages), figsize=(8.0, 2.3))
hi = exact.max()
for ax, img, t in zip(axes, stages, titles):
    ax.imshow(hi - img, cmap="gray", vmin=0, vmax=hi, interpolation="nearest")
    ax.set_title(t, fontsize=8)
    ax.axis("off")
fig.tight_layout()
fig.savefig("docs/images/phantom_stages.png", dpi=100)
print("wrote docs/images/phantom_stages.png")
PY
