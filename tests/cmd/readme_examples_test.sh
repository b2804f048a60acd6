#!/bin/sh
# The README's examples run as written from a fresh clone (issue #10). Every
# sh block that follows the line "<!-- tested by tests/cmd/readme_examples_test.sh -->"
# in README.md is extracted (continuation lines joined) and each command is
# run, exactly as it stands, in a folder laid out like a fresh clone next to
# ../shared: build/ -> the build folder, ../shared/data -> FWVR_DATA_DIR, no
# out/. A command fails the test by its exit status, and every "-o PATH" it
# names must exist afterwards and be non-empty. Commands that read
# ../shared/data are skipped (with a notice) when the data is absent.
#
# usage: readme_examples_test.sh SOURCE_DIR BINARY_DIR DATA_DIR WORK_DIR
set -eu
src=$1 bin=$2 data=$3 work=$4

rm -rf "$work"
mkdir -p "$work/clone" "$work/shared"
ln -s "$bin" "$work/clone/build"
[ -d "$data" ] && ln -s "$(cd "$data" && pwd)" "$work/shared/data"

# The commands, one per line.
awk '
  /<!-- tested by tests\/cmd\/readme_examples_test.sh -->/ { armed = 1; next }
  armed && /^```sh/ { inblock = 1; armed = 0; next }
  inblock && /^```/ { inblock = 0; next }
  inblock {
    line = $0
    sub(/^[ \t]+/, "", line)
    if (line ~ /^#/ || line == "") next
    if (line ~ /\\$/) { sub(/\\$/, "", line); pending = pending line; next }
    print pending line
    pending = ""
  }' "$src/README.md" > "$work/commands.txt"

n=$(wc -l < "$work/commands.txt")
[ "$n" -ge 3 ] || { echo "FAIL: only $n commands found after the marker in README.md"; exit 1; }

cd "$work/clone"
ran=0
while IFS= read -r cmd; do
  case "$cmd" in
    *../shared/data*)
      if [ ! -d ../shared/data ]; then echo "SKIP (no data): $cmd"; continue; fi ;;
  esac
  echo "RUN: $cmd"
  status=0
  sh -c "$cmd" > "$work/last.log" 2>&1 || status=$?
  if [ "$status" -ne 0 ]; then
    cat "$work/last.log"
    echo "FAIL: exit status $status from: $cmd"
    exit 1
  fi
  # Outputs it names with -o must exist.
  out=$(printf '%s\n' "$cmd" | sed -n 's/.* -o \([^ ]*\).*/\1/p')
  if [ -n "$out" ] && [ ! -s "$out" ]; then
    cat "$work/last.log"
    echo "FAIL: $cmd did not write $out"
    exit 1
  fi
  ran=$((ran + 1))
done < "$work/commands.txt"
echo "readme examples: $ran of $n commands ran"
[ "$ran" -ge 1 ]
