#!/usr/bin/env bash
# Smoke test of fwvr-viewer (ctest viewer/smoke, label gl). Starts fwvr-server
# on an ephemeral port with a 128^3 phantom, lets the viewer render the final
# stage of one view under the caller's X display (ctest runs inside
# xvfb-run) and read its image area back, fetches the same view with the
# headless client, and compares the two in 8-bit display levels with
# fwvr-viewer-compare (tolerance documented there: at most 1 level, on at
# most 1% of the pixels).
#
# usage: viewer_smoke_test.sh VIEWER COMPARE SERVER CLIENT WORKDIR
# exit: 0 pass, 1 fail, 77 skipped (no DISPLAY)
set -euo pipefail
viewer=$1 compare=$2 server=$3 client=$4 work=$5

if [[ -z "${DISPLAY:-}" ]]; then
  echo "viewer smoke test skipped: DISPLAY is not set (run ctest under xvfb-run -a)"
  exit 77
fi
for program in "$viewer" "$compare" "$server" "$client"; do
  if [[ "$program" == missing:* ]]; then
    echo "FAIL: ${program#missing:} is not built in this tree (its sources are missing)"
    exit 1
  fi
  [[ -x "$program" ]] || { echo "FAIL: $program is not an executable"; exit 1; }
done

rm -rf "$work"
mkdir -p "$work"
cd "$work"

"$server" --port 0 --phantom-size 128 > server.log 2>&1 &
server_pid=$!
trap 'kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true' EXIT
port=""
for _ in $(seq 1 300); do
  port=$(sed -n 's/^listening on [^ ]*:\([0-9][0-9]*\).*/\1/p' server.log | head -n 1)
  [[ -n "$port" ]] && break
  kill -0 "$server_pid" 2>/dev/null || { echo "FAIL: fwvr-server exited"; cat server.log; exit 1; }
  sleep 0.1
done
[[ -n "$port" ]] || { echo "FAIL: fwvr-server did not print its port"; cat server.log; exit 1; }

direction=1,0.35,0.2
levels=3
# 128 x 200 window: the image area (above the 31-pixel status bar) holds the
# 128 x 128 image one pixel per image pixel (128^3 voxels of spacing 1, zoom 1:
# M = 128, s = 1), so the read-back needs no resampling.
if ! "$viewer" --host 127.0.0.1 --port "$port" --dataset phantom --direction "$direction" \
      --levels "$levels" --width 128 --height 200 --timeout 60 --screenshot shot.exr > viewer.log 2>&1; then
  echo "FAIL: fwvr-viewer"; cat viewer.log; tail -n 20 server.log; exit 1
fi
cat viewer.log
# "screenshot shot.exr 128x128 size 128 pixel 1 direction X,Y,Z up X,Y,Z window W level L"
line=$(grep '^screenshot ' viewer.log)
read -r _ _ _ _ size _ pixel _ sent_direction _ up _ window _ level rest <<< "$line"
invert=()
[[ "$rest" == *inverted* ]] && invert=(--invert)

# The viewer's wavelet (haar, its default; fwvr-client's is cdf97).
"$client" --headless --host 127.0.0.1 --port "$port" --dataset phantom --direction "$sent_direction" \
  --up "$up" --size "$size" --pixel "$pixel" --levels "$levels" --wavelet haar --out-prefix ref --format exr \
  > client.log 2>&1 || { echo "FAIL: fwvr-client --headless"; cat client.log; exit 1; }
reference=$(ls ref_*_s*.exr 2>/dev/null | sort -V | tail -n 1)
[[ -n "$reference" ]] || { echo "FAIL: the headless client wrote no image"; cat client.log; exit 1; }
echo "reference $reference (final stage of the headless client)"

"$compare" shot.exr "$reference" --window "$window" --level "$level" "${invert[@]}"
