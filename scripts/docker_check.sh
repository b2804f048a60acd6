#!/usr/bin/env bash
# Builds docker/Dockerfile for real with podman and checks the image: the
# server starts from it with a token over TLS, the headless client streams a
# view from it, and the image's health check passes with a changed port and
# the token (and fails with a wrong token).
#
# No Docker engine runs on the project's machines, so the image is built by
# Debian's podman with chroot isolation (crun cannot create cgroups there),
# on base images made from the Debian package mirror with debootstrap
# (docker.io/library/debian:bookworm and :bookworm-slim, imported once and
# kept). The server is then run with `podman run` when that works here, and
# otherwise from the image's exported file system under chroot, as the
# image's non-root user with the image's environment and entrypoint.
#
# usage: scripts/docker_check.sh [--install] [--keep]
#   --install  apt-get install podman and debootstrap when they are missing
#   --keep     keep the work folder (build-docker/) and the image
# exit: 0 pass, 1 fail, 77 skipped (podman or debootstrap missing, or not root)
# Takes a clean build of the image: ~10-20 min on 2 cores; not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
install=0 keep=0
for a in "$@"; do
  case "$a" in
    --install) install=1 ;;
    --keep) keep=1 ;;
    *) echo "usage: $0 [--install] [--keep]" >&2; exit 2 ;;
  esac
done

if [[ $install == 1 ]] && { ! command -v podman > /dev/null || ! command -v debootstrap > /dev/null; }; then
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q podman debootstrap
fi
for tool in podman debootstrap; do
  command -v "$tool" > /dev/null || { echo "docker check skipped: $tool is missing (--install installs it)"; exit 77; }
done
[[ $(id -u) == 0 ]] || { echo "docker check skipped: debootstrap and chroot need root"; exit 77; }

work=$root/build-docker
mkdir -p "$work"
image=localhost/fwvr-server:check
mirror=$(sed -n 's/^URIs: *\(http[^ ]*debian\)$/\1/p' /etc/apt/sources.list.d/debian.sources 2> /dev/null | head -n 1)
mirror=${mirror:-http://deb.debian.org/debian}

# 1. Base images from the mirror (the slim one is the same minbase tree
#    without documentation and locales, as Debian's -slim images are).
for tag in bookworm bookworm-slim; do
  if podman image exists "docker.io/library/debian:$tag"; then continue; fi
  rootfs=$work/rootfs-$tag
  if [[ ! -x $rootfs/bin/sh ]]; then
    rm -rf "$rootfs"
    if [[ $tag == bookworm-slim && -x $work/rootfs-bookworm/bin/sh ]]; then
      cp -a "$work/rootfs-bookworm" "$rootfs"
      rm -rf "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    else
      echo "== debootstrap --variant=minbase bookworm ($mirror) for debian:$tag"
      debootstrap --variant=minbase bookworm "$rootfs" "$mirror" > "$work/debootstrap-$tag.log" 2>&1 ||
        { echo "FAIL: debootstrap (log: $work/debootstrap-$tag.log)"; tail -n 20 "$work/debootstrap-$tag.log"; exit 1; }
      rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
    fi
  fi
  tar -C "$rootfs" -c . | podman import - "docker.io/library/debian:$tag" > /dev/null
  echo "imported docker.io/library/debian:$tag"
done

# 2. The image, from the tree as it is (git's files only: no build folders).
context=$work/context
rm -rf "$context"
mkdir -p "$context"
git ls-files -z | tar --null -T - -c | tar -C "$context" -x
echo "== podman build (chroot isolation); log: $work/build.log"
start=$(date +%s)
# --format docker: the OCI image format has no HEALTHCHECK, podman would drop it.
if ! podman build --format docker --isolation chroot --network host -f docker/Dockerfile -t "$image" "$context" > "$work/build.log" 2>&1; then
  echo "FAIL: podman build"; tail -n 30 "$work/build.log"; exit 1
fi
echo "built $image in $(( $(date +%s) - start )) s, $(podman image inspect "$image" --format '{{.Size}}') bytes"

# 3. Start the image's server on a changed port, with a token over TLS (a
#    CA and a server certificate for localhost / 127.0.0.1 made here), its
#    entrypoint and health check taken from the image itself.
port=7419
token=docker-check-$$
tls=$work/tls
rm -rf "$tls"
mkdir -p "$tls"
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 2 -subj /CN=fwvr-docker-check-ca \
  -keyout "$tls/ca.key" -out "$tls/ca.pem" -addext basicConstraints=critical,CA:TRUE \
  -addext keyUsage=critical,keyCertSign,cRLSign > /dev/null 2>&1
printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n' > "$tls/server.ext"
openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj /CN=localhost -keyout "$tls/key.pem" \
  -out "$tls/server.csr" > /dev/null 2>&1
openssl x509 -req -days 2 -set_serial 2 -in "$tls/server.csr" -CA "$tls/ca.pem" -CAkey "$tls/ca.key" \
  -extfile "$tls/server.ext" -out "$tls/cert.pem" > /dev/null 2>&1
inspect() {  # $1 = python expression on the image's inspect record d; prints NUL-separated strings
  podman image inspect "$image" | python3 -c 'import json, sys
d = json.load(sys.stdin)[0]
sys.stdout.write("".join(x + "\0" for x in '"$1"'))'
}
mapfile -d '' entrypoint < <(inspect 'd["Config"]["Entrypoint"]')
mapfile -d '' image_env < <(inspect 'd["Config"]["Env"]')
mapfile -d '' health < <(inspect '(d["Healthcheck"]["Test"][1:] if d.get("Healthcheck") else [])')
[[ ${#entrypoint[@]} -gt 0 ]] || { echo "FAIL: the image has no entrypoint"; exit 1; }
[[ ${#health[@]} -gt 0 ]] || { echo "FAIL: the image has no health check (built without --format docker?)"; exit 1; }
run_env=("FWVR_PORT=$port" "FWVR_TOKEN=$token" FWVR_TLS_CERT=/tls/cert.pem FWVR_TLS_KEY=/tls/key.pem
         FWVR_TLS_NAME=localhost FWVR_TLS_CA=/tls/ca.pem)
log=$work/server.log
pid=""
cid=""
fsroot=""
cleanup() {
  [[ -n "$pid" ]] && { kill "$pid" 2> /dev/null || true; wait "$pid" 2> /dev/null || true; }
  podman rm -f "${name:-none}" > /dev/null 2>&1 || true
  [[ -n "$fsroot" && $keep == 0 ]] && rm -rf "$fsroot"
  [[ $keep == 0 ]] && podman rmi -f "$image" > /dev/null 2>&1 || true
}
trap cleanup EXIT
mode=""
podman_env=()
for e in "${run_env[@]}"; do podman_env+=(-e "$e"); done
name=fwvr-docker-check-$$
if cid=$(podman run -d --rm --name "$name" --network host --cgroups=disabled -v "$tls:/tls:ro" "${podman_env[@]}" "$image" \
           --phantom-size 64 2> "$work/run.err"); then
  mode=podman
  podman logs -f "$cid" > "$log" 2>&1 &
  pid=$!
else
  cid=""
  why=$(grep -m 1 -o 'crun: .*' "$work/run.err" || tail -n 1 "$work/run.err")
  echo "podman run does not start here (${why:0:160}); running the image under chroot"
  fsroot=$work/image-fs
  rm -rf "$fsroot"
  mkdir -p "$fsroot"
  tmp=$(podman create "$image")
  podman export "$tmp" | tar -C "$fsroot" -x
  podman rm "$tmp" > /dev/null
  mkdir -p "$fsroot/tls"
  cp "$tls/cert.pem" "$tls/key.pem" "$tls/ca.pem" "$fsroot/tls/"
  chown -R 10001:10001 "$fsroot/tls"
  chmod 0600 "$fsroot/tls/key.pem"
  mode=chroot
  # As the image's user (fwvr, uid 10001), with the image's environment and ours on top.
  chroot --userspec=10001:10001 "$fsroot" /usr/bin/env -i "${image_env[@]}" HOME=/ "${run_env[@]}" \
    "${entrypoint[@]}" --phantom-size 64 > "$log" 2>&1 &
  pid=$!
fi
for _ in $(seq 1 600); do
  grep -q "^listening on" "$log" 2> /dev/null && break
  kill -0 "$pid" 2> /dev/null || { echo "FAIL: the image's server exited"; cat "$log"; exit 1; }
  sleep 0.2
done
grep -q "^listening on .*:$port" "$log" || { echo "FAIL: the server did not listen on $port"; cat "$log"; exit 1; }
echo "server from the image ($mode): $(grep '^listening on' "$log")"

# 4. A view from it over TLS with the token, with the host's headless client.
client=${FWVR_CLIENT:-$root/build/client/fwvr-client}
[[ -x $client ]] || { echo "FAIL: $client is not built (scripts/build.sh, or set FWVR_CLIENT)"; exit 1; }
( cd "$work" && "$client" --headless --port "$port" --token "$token" --tls --tls-ca "$tls/ca.pem" \
    --tls-name localhost --dataset phantom --size 64 --levels 2 --out-prefix docker_view --format pfm \
    > client.log 2>&1 ) ||
  { echo "FAIL: streaming a view from the image"; cat "$work/client.log"; tail -n 20 "$log"; exit 1; }
echo "view streamed over TLS: $(ls "$work"/docker_view_*.pfm | wc -l) stage images; $(tail -n 1 "$work/client.log" | cut -c1-160)"

# 5. The image's own health check command, with the image's environment.
run_health() {  # $1 = the token the check is given
  if [[ $mode == podman ]]; then
    podman exec -e "FWVR_TOKEN=$1" "$cid" "${health[@]}"
  else
    chroot --userspec=10001:10001 "$fsroot" /usr/bin/env -i "${image_env[@]}" HOME=/ "${run_env[@]}" \
      "FWVR_TOKEN=$1" "${health[@]}"
  fi
}
run_health "$token" > "$work/health.log" 2>&1 || { echo "FAIL: health check"; cat "$work/health.log"; exit 1; }
echo "health check passed on port $port with the token over TLS"
if run_health wrong-token > "$work/health_bad.log" 2>&1; then
  echo "FAIL: the health check passed with a wrong token"; exit 1
fi
echo "health check fails with a wrong token: $(tail -n 1 "$work/health_bad.log" | cut -c1-120)"
echo "docker check passed"
