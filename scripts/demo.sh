#!/usr/bin/env bash
# The main job (README): install what is missing, build, start fwvr-server on
# the built-in head phantom behind a simulated 128 kbit/s link, and stream a
# view to the viewer (when there is a display) or the headless client over
# the coded stream (protocol v3), printing bytes, the estimated PSNR and times
# per refresh. Then render the phantom (and the real CT head when
# ../shared/data is present) offline with fwvr-render into out/.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release ${FWVR_CMAKE_ARGS:-} > /dev/null
cmake --build build -j "$(nproc)"
mkdir -p out

KBPS=${FWVR_LINK_KBPS:-128}
LAT=${FWVR_LINK_LATENCY_MS:-25}
echo "== fwvr-server: phantom 128^3, link ${KBPS} kbit/s, ${LAT} ms each way (round trip $((2 * LAT)) ms) =="
build/server/fwvr-server --port 0 --phantom-size 128 --link-kbps "$KBPS" --link-latency-ms "$LAT" \
  > out/server.out 2> out/server.log &
SERVER=$!
trap 'kill $SERVER 2>/dev/null || true' EXIT
PORT=""
for _ in $(seq 1 600); do
  PORT=$(sed -n 's/^listening on .*:\([0-9]*\)$/\1/p' out/server.out)
  [ -n "$PORT" ] && break
  kill -0 $SERVER 2>/dev/null || { cat out/server.log; exit 1; }
  sleep 0.1
done
[ -n "$PORT" ] || { echo "server did not start"; cat out/server.log; exit 1; }

if [ -n "${DISPLAY:-}" ] && [ -z "${FWVR_HEADLESS:-}" ]; then
  echo "== fwvr-viewer on port $PORT (drag to rotate, Q to quit) =="
  build/client/viewer/fwvr-viewer --port "$PORT" --levels 3 --invert
else
  echo "== fwvr-client --headless on port $PORT: 256^2 view (the volume fitted), cdf97 J = 3 (the client's default wavelet), coded stream =="
  build/client/fwvr-client --headless --port "$PORT" --direction 1,0.4,0.25 --size 256 --levels 3 \
    --coding embedded --refresh-ms 250 --out-prefix out/stream --format png --log out/stages.jsonl
  echo "refresh     bytes  est. PSNR dB  ms since request  reconstruction ms"
  awk -F'[,:}]' '{ for (i = 1; i < NF; i += 2) v[$i] = $(i + 1);
      printf "%7s  %8s  %12s  %16s  %17s\n", v["\"stage\""], v["\"bytes\""], v["\"psnr_db\""],
             v["\"ms_since_request\""], v["\"reconstruction_ms\""] }' out/stages.jsonl
fi
kill $SERVER 2>/dev/null || true
wait $SERVER 2>/dev/null || true
trap - EXIT

R=build/render/fwvr-render
echo "== fwvr-render: phantom 128^3, default method (the tolerance rule: es6, 20 % padding, fit), coded stream (cdf97, its default) J = 3, every stage =="
$R --phantom 128 --direction 1,0.4,0.25 --levels 3 --stages -o out/phantom.exr
$R --phantom 128 --direction 1,0.4,0.25 -o out/phantom.png
$R --phantom 128 --direction 1,0.4,0.25 --analytic -o out/phantom_analytic.png
DATA=${FWVR_DATA_DIR:-../shared/data}
if [ -f "$DATA/cthead_stanford/CThead.nhdr" ]; then
  echo "== fwvr-render: CT head 256x256x113 (1:1:2), oblique view =="
  $R --volume "$DATA/cthead_stanford/CThead.nhdr" --direction 1,1,0.3 -o out/cthead.exr
  $R --volume "$DATA/cthead_stanford/CThead.nhdr" --direction 1,1,0.3 -o out/cthead.png
else
  echo "(no $DATA: skipping the CT head)"
fi
ls out
