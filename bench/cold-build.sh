#!/usr/bin/env bash
# A cold `cargo build --timings` as BENCHMARKS.md records it, in a scratch target directory that
# is deleted afterwards (the worktree's own target/ is not touched):
#
#   bench/cold-build.sh server            # the default member (`cargo build`)
#   bench/cold-build.sh workspace --workspace
#
# Writes bench/out/cold-NAME.log (start/end time, the load average every 30 s, cargo's output and
# `/usr/bin/time -v` if present) and bench/out/cold-NAME.html (cargo's timing report).
set -euo pipefail
name="${1:?usage: bench/cold-build.sh NAME [cargo build args...]}"
shift
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
out="$here/out"
mkdir -p "$out"
scratch="$(mktemp -d "${TMPDIR:-/tmp}/swarmstep-cold-XXXXXX")"
log="$out/cold-$name.log"
load() { cut -d' ' -f1-3 /proc/loadavg; }
echo "start $(date -u +%H:%M:%S) UTC, $(nproc) cores, load $(load)" > "$log"
( while sleep 30; do echo "load $(date -u +%H:%M:%S) $(load)"; done ) >> "$log" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true; rm -rf "$scratch"' EXIT
timer=()
[ -x /usr/bin/time ] && timer=(/usr/bin/time -v)
cd "$root"
status=0
CARGO_TARGET_DIR="$scratch" "${timer[@]}" cargo build --timings "$@" >> "$log" 2>&1 || status=$?
kill $sampler 2>/dev/null || true
echo "end $(date -u +%H:%M:%S) UTC, load $(load), cargo exit $status" >> "$log"
cp "$scratch/cargo-timings/cargo-timing.html" "$out/cold-$name.html" 2>/dev/null || true
echo "log: $log" >&2
exit "$status"
