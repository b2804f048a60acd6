#!/bin/sh
# Cross-check of fwvr-server's built-in link shaping against the kernel's:
# the server runs unshaped in one network namespace, the client in another,
# joined by a veth pair whose server end is shaped with tc (tbf rate + netem
# delay). Only addresses inside the two namespaces this script creates are
# used (10.233.77.1/2 on the veth pair). Not run by ctest: it needs root
# (CAP_NET_ADMIN) and exits 77 ("skipped") without it.
#
# Usage: tc_shaping.sh BUILD_DIR [KBPS] [LATENCY_MS]
# Prints the client's stage log and, per stage, bytes / rate + latency.
set -eu
BUILD=${1:?usage: tc_shaping.sh BUILD_DIR [KBPS] [LATENCY_MS]}
KBPS=${2:-128}
LAT=${3:-50}
NS_S=fwvr_tc_srv_$$
NS_C=fwvr_tc_cli_$$
if [ "$(id -u)" != 0 ] || ! ip netns add "$NS_S" 2>/dev/null; then
  echo "skipped: needs root and network namespaces" >&2
  exit 77
fi
cleanup() {
  [ -n "${SERVER_PID:-}" ] && kill "$SERVER_PID" 2>/dev/null || true
  ip netns del "$NS_S" 2>/dev/null || true
  ip netns del "$NS_C" 2>/dev/null || true
}
trap cleanup EXIT INT TERM
ip netns add "$NS_C"
ip link add fwvr_s$$ netns "$NS_S" type veth peer name fwvr_c$$ netns "$NS_C"
ip -n "$NS_S" addr add 10.233.77.1/30 dev fwvr_s$$
ip -n "$NS_C" addr add 10.233.77.2/30 dev fwvr_c$$
ip -n "$NS_S" link set lo up
ip -n "$NS_C" link set lo up
ip -n "$NS_S" link set fwvr_s$$ up
ip -n "$NS_C" link set fwvr_c$$ up
# Server -> client: netem delay, then a token bucket at the rate (tbf as netem's child).
if ! ip netns exec "$NS_S" tc qdisc add dev fwvr_s$$ root handle 1: netem delay "${LAT}ms" ||
   ! ip netns exec "$NS_S" tc qdisc add dev fwvr_s$$ parent 1:1 handle 10: tbf rate "${KBPS}kbit" burst 1540 latency 10s; then
  echo "skipped: the kernel has no netem/tbf qdisc here (sch_netem, sch_tbf modules)" >&2
  exit 77
fi

OUT=$(mktemp -d)
ip netns exec "$NS_S" "$BUILD/server/fwvr-server" --bind 10.233.77.1 --port 7341 --phantom-size 128 \
  >"$OUT/server.out" 2>"$OUT/server.err" &
SERVER_PID=$!
for _ in $(seq 1 100); do grep -q listening "$OUT/server.out" 2>/dev/null && break; sleep 0.1; done
ip netns exec "$NS_C" timeout 120 "$BUILD/client/fwvr-client" --headless --host 10.233.77.1 --port 7341 \
  --dataset phantom --direction 1,0.35,0.2 --size 256 --fit --levels 3 --log "$OUT/stages.jsonl"
echo "stages through tc (rate ${KBPS} kbit/s, delay ${LAT} ms):"
cat "$OUT/stages.jsonl"
# Model: bytes / rate + one-way delay (the request's own delay on the
# unshaped client -> server direction is zero here).
awk -v kbps="$KBPS" -v lat="$LAT" -F'[:,]' '{
  for (i = 1; i <= NF; i++) { if ($i ~ /"bytes"/) b = $(i+1); if ($i ~ /"ms_since_request"/) t = $(i+1) }
  printf "bytes %d  measured %.1f ms  model %.1f ms\n", b, t, b * 8 / kbps + lat
}' "$OUT/stages.jsonl"
rm -rf "$OUT"
