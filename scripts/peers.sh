#!/usr/bin/env bash
# Peers of fwvr on the same phantom and view: plastimatch drr (Siddon "exact"
# and "uniform" sampling) and VTK 9.1 additive ray casting
# (scripts/vtk_drr.py), timed on one thread, compared with the analytic
# projection. Writes docs/results/peers.csv (+ peers_images.png via
# scripts/plot_links.py). Optional: not a test dependency.
#
# usage: scripts/peers.sh [BUILD_DIR (build-links)] [OUT_DIR (docs/results)] [--quick]
#        [--phantom N (256)] [--size M (512)] [--pixel S (N / M)] [--tag T]
# --tag writes peers_T.csv and peers_images_T.png instead of peers.csv and
# peers_images.png (the pixel = voxel runs: --phantom 256 --size 256 --pixel 1,
# --phantom 512 --size 512 --pixel 1).
#
# Geometry (fwvr convention, common/geometry.h): pixel (c, r) of M x M is the
# ray along d through (c - M/2) s u + (r - M/2) s v; the volume (phantom.mha,
# written by fwvr-peers-bench) has voxel (i, j, k) at (i - N/2, j - N/2, k - N/2) mm.
# plastimatch drr is a cone-beam DRR; parallel projection is approximated by
# SAD = SID = 1e5 mm (magnification 1 at the isocentre; over the +-128 mm of
# the volume the ray spread changes the scale by <= 0.13 %, 0.3 pixel at the
# image edge). Its detector: -r "M M" pixels, -z "M s  M s" mm, image centre
# -c "M/2 M/2" (pixel index of the isocentre, fwvr's M/2 rather than plastimatch's
# default (M-1)/2), --vup = -v (the top row is at -v), --nrm = -d (the
# detector normal points back to the source), -P none (values are already
# attenuation, no HU conversion). Every peer image is then checked against
# the analytic one over the 8 flips/transposes and the best one is reported
# (expected: identity; the chosen one is written to the CSV), and its gain is
# fitted by least squares (reported; fwvr's own fitted gain is shown too).
set -euo pipefail
quick=0 n=256 m=512 pix="" tag=""
pos=()
while (($#)); do
  case $1 in
    --quick) quick=1 ;;
    --phantom) n=$2; shift ;;
    --size) m=$2; shift ;;
    --pixel) pix=$2; shift ;;
    --tag) tag=_$2; shift ;;
    *) pos+=("$1") ;;
  esac
  shift
done
build=${pos[0]:-build-links}
out=${pos[1]:-docs/results}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

need=()
command -v plastimatch >/dev/null || need+=(plastimatch)
/usr/bin/python3 -c 'import vtk' 2>/dev/null || need+=(python3-vtk9)
command -v xvfb-run >/dev/null || need+=(xvfb xauth)
/usr/bin/python3 -c 'import numpy' 2>/dev/null || need+=(python3-numpy)
if ((${#need[@]})); then
  echo "peers.sh: installing ${need[*]}" >&2
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
fi

bench="$build/bench/fwvr-peers-bench"
[[ -x $bench ]] || { echo "peers.sh: $bench missing (ninja -C $build fwvr-peers-bench)" >&2; exit 1; }
work=$(mktemp -d /tmp/fwvr_peers.XXXXXX)
trap 'rm -rf "$work"' EXIT
if ((quick)); then n=128; m=256; reps=2; else reps=5; fi
export OMP_NUM_THREADS=1 FWVR_THREADS=1
"$bench" --phantom $n --size $m --out "$work" --repeats $reps ${pix:+--pixel $pix}
read -r _ dx dy dz < <(grep '^d ' "$work/view.txt")
read -r _ ux uy uz < <(grep '^u ' "$work/view.txt")
read -r _ vx vy vz < <(grep '^v ' "$work/view.txt")
s=$(awk '/^pixel/{print $2}' "$work/view.txt")
fov=$(awk -v m=$m -v s=$s 'BEGIN{print m*s}')
half=$((m / 2))

ms_of() { # command... -> wall ms (median of $reps)
  local t=() i
  for ((i = 0; i < reps; i++)); do
    local t0 t1
    t0=$(date +%s%N); "$@" >/dev/null 2>&1; t1=$(date +%s%N)
    t+=($(((t1 - t0) / 1000)))
  done
  printf '%s\n' "${t[@]}" | sort -n | awk '{a[NR]=$1} END{printf "%.1f", a[int((NR+1)/2)]/1000}'
}

for alg in exact uniform; do
  args=(drr -A cpu -i $alg -P none --sad 100000 --sid 100000 -r "$m $m" -z "$fov $fov" -c "$half $half"
        -n "$(awk -v a=$dx 'BEGIN{print -a}') $(awk -v a=$dy 'BEGIN{print -a}') $(awk -v a=$dz 'BEGIN{print -a}')"
        --vup "$(awk -v a=$vx 'BEGIN{print -a}') $(awk -v a=$vy 'BEGIN{print -a}') $(awk -v a=$vz 'BEGIN{print -a}')"
        -o "0 0 0" -t pfm -O "$work/plast_${alg}_" "$work/phantom.mha")
  plastimatch "${args[@]}" >"$work/plast_$alg.log" 2>&1 || { cat "$work/plast_$alg.log" >&2; exit 1; }
  # Time of the whole command (reads the 64 MiB volume each time) and of a
  # 1-pixel run (load + setup only): the difference is the ray casting.
  ms_full=$(ms_of plastimatch "${args[@]}")
  sub=(drr -A cpu -i $alg -P none --sad 100000 --sid 100000 -r "$m $m" -z "$fov $fov" -c "$half $half"
       -n "${args[12]}" --vup "${args[14]}" -o "0 0 0" -w "0 0 0 0" -t pfm -O "$work/sub_" "$work/phantom.mha")
  ms_load=$(ms_of plastimatch "${sub[@]}")
  echo "plastimatch_$alg $ms_full $ms_load $(ls "$work"/plast_${alg}_*.pfm | head -1)" >>"$work/runs.txt"
done

peak=$(/usr/bin/python3 - "$work/analytic.pfm" <<'PY'
import sys, numpy as np
f = open(sys.argv[1], 'rb'); f.readline(); w, h = map(int, f.readline().split()); f.readline()
print(float(np.fromfile(f, '<f4').max()))
PY
)
vtk_ms=$(xvfb-run -a /usr/bin/python3 scripts/vtk_drr.py "$work/phantom.mha" "$work/vtk.pfm" --size $m --pixel $s \
  --d $dx,$dy,$dz --u $ux,$uy,$uz --v $vx,$vy,$vz --peak "$peak" --repeats $reps | tail -1)
echo "vtk_additive $vtk_ms 0 $work/vtk.pfm" >>"$work/runs.txt"
for csv in "$work"/fwvr_*.csv; do  # one per kernel (fwvr-peers-bench --interp, default cubic,kb6)
  k=$(basename "$csv" .csv); k=${k#fwvr_}
  fwvr_ms=$(awk -F, 'NR>1{print $4}' "$csv" | sort -n | awk '{a[NR]=$1} END{print a[int((NR+1)/2)]}')
  echo "fwvr_fvr_$k $fwvr_ms 0 ${csv%.csv}.pfm" >>"$work/runs.txt"
done

mkdir -p "$out"
/usr/bin/python3 - "$work" "$out" $n $m "$tag" <<'PY'
import sys, numpy as np
work, out, n, m = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
def rd(p):
    f = open(p, 'rb'); t = f.readline().strip(); w, h = map(int, f.readline().split()); sc = float(f.readline())
    a = np.fromfile(f, '<f4' if sc < 0 else '>f4').reshape(h, w)
    return a[::-1].astype(np.float64)  # PFM bottom row first -> row 0 on top
ana, smo = rd(work + '/analytic.pfm'), rd(work + '/smoothed.pfm')
ops = {'identity': lambda a: a, 'flip_rows': lambda a: a[::-1], 'flip_cols': lambda a: a[:, ::-1],
       'rotate180': lambda a: a[::-1, ::-1], 'transpose': lambda a: a.T, 'transpose_flip_rows': lambda a: a.T[::-1],
       'transpose_flip_cols': lambda a: a.T[:, ::-1], 'antitranspose': lambda a: a.T[::-1, ::-1]}
def nrmse(a, r): return np.sqrt(((a - r) ** 2).mean()) / (r.max() - r.min())
def gain(a, r): return float((a * r).sum() / (a * a).sum())
fw_ms = None
rows = []
for line in open(work + '/runs.txt'):
    peer, ms, ms_load, path = line.split()
    img = rd(path)
    best = min(ops, key=lambda k: nrmse(gain(ops[k](img), ana) * ops[k](img), ana))
    a = ops[best](img); g = gain(a, ana)
    rows.append(dict(peer=peer, ms=float(ms) - float(ms_load), ms_whole=float(ms), ms_setup=float(ms_load),
                     nrmse=nrmse(g * a, ana), nrmse_raw=nrmse(a, ana), nrmse_smoothed=nrmse(gain(a, smo) * a, smo),
                     gain=g, orientation=best))
fw = next((r for r in rows if r['peer'] == 'fwvr_fvr_cubic'), None) or next(r for r in rows if r['peer'].startswith('fwvr'))
tag = sys.argv[5] if len(sys.argv) > 5 else ''
with open(out + f'/peers{tag}.csv', 'w') as f:
    f.write('peer,ms,ms_whole_command,ms_setup,time_over_fwvr,nrmse,nrmse_unfitted,nrmse_smoothed,fitted_gain,'
            'orientation,phantom,size,threads\n')
    for r in rows:
        f.write(f"{r['peer']},{r['ms']:.1f},{r['ms_whole']:.1f},{r['ms_setup']:.1f},{r['ms'] / fw['ms']:.2f},"
                f"{r['nrmse']:.5f},{r['nrmse_raw']:.5f},{r['nrmse_smoothed']:.5f},{r['gain']:.4f},"
                f"{r['orientation']},{n},{m},1\n")
print(open(out + f'/peers{tag}.csv').read())
try:
    import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, len(rows) + 1, figsize=(3.2 * (len(rows) + 1), 6.4))
    ax[0, 0].imshow(ana, cmap='gray'); ax[0, 0].set_title('analytic', fontsize=8)
    ax[1, 0].axis('off')
    for i, r in enumerate(rows):
        for line in open(work + '/runs.txt'):
            if line.split()[0] == r['peer']: img = ops[r['orientation']](rd(line.split()[3])) * r['gain']
        ax[0, i + 1].imshow(img, cmap='gray'); ax[0, i + 1].set_title(f"{r['peer']} ({r['orientation']})", fontsize=8)
        ax[1, i + 1].imshow(img - ana, cmap='RdBu', vmin=-0.1 * ana.max(), vmax=0.1 * ana.max())
        ax[1, i + 1].set_title(f"minus analytic, NRMSE {r['nrmse']:.4f}", fontsize=8)
    for a in ax.flat: a.set_xticks([]); a.set_yticks([])
    for ext in ('png', 'svg'): fig.savefig(f'{out}/peers_images{tag}.{ext}', dpi=100, bbox_inches='tight')
except ImportError:
    pass
PY
