#!/usr/bin/env bash
# Installs the Debian 12 packages fwvr needs, when any is missing (or always
# under CI=true, whose machines start fresh). Needs root or sudo.
set -euo pipefail

PACKAGES=(
  cmake ninja-build pkg-config g++
  libfftw3-dev zlib1g-dev libpng-dev libspdlog-dev libopenexr-dev libimath-dev libinsighttoolkit5-dev
  libboost-dev protobuf-compiler libprotobuf-dev
  libssl-dev openssl ca-certificates  # TLS (common/tls.h); openssl makes the TLS tests' certificates
  libglfw3-dev libgl-dev libgl1-mesa-dri xvfb xauth
  catch2
  haproxy  # the scale-out test (tests/cmd/haproxy_failover.cpp)
  libcli11-dev nlohmann-json3-dev  # command lines and config files; JSON output
  libopenjp2-7-dev libopenjp2-tools openjph-tools libjxl-tools  # fwvr-coding-bench's codecs
  clang-14 libfuzzer-14-dev libclang-rt-14-dev  # scripts/fuzz.sh: libFuzzer harnesses, ASan, UBSan
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ "${#missing[@]}" -eq 0 ] && [ "${CI:-}" != "true" ]; then
  echo "install_deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install_deps: installing ${missing[*]:-(refresh under CI)}"
start=$(date +%s)
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
echo "install_deps: done in $(( $(date +%s) - start )) s"
