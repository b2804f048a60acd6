#!/usr/bin/env bash
# The main job (README): install what is missing, build, then render the
# built-in head phantom (and the real CT head when ../shared/data is present)
# to EXR and PNG with fwvr-render, printing each step's time and memory.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release ${FWVR_CMAKE_ARGS:-} > /dev/null
cmake --build build -j "$(nproc)"
mkdir -p out
R=build/server/fwvr-render
echo "== phantom 128^3, cubic, 20 % padding, Haar J = 3, every stage =="
$R --phantom 128 --direction 1,0,0 --levels 3 --stages -o out/phantom.exr
$R --phantom 128 --direction 1,0,0 -o out/phantom.png
$R --phantom 128 --direction 1,0,0 --analytic -o out/phantom_analytic.png
DATA=${FWVR_DATA_DIR:-../shared/data}
if [ -f "$DATA/cthead_stanford/CThead.nhdr" ]; then
  echo "== CT head 256x256x113 (1:1:2), oblique view =="
  $R --volume "$DATA/cthead_stanford/CThead.nhdr" --direction 1,1,0.3 -o out/cthead.exr
  $R --volume "$DATA/cthead_stanford/CThead.nhdr" --direction 1,1,0.3 -o out/cthead.png
else
  echo "(no $DATA: skipping the CT head)"
fi
ls -l out
