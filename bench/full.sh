#!/usr/bin/env bash
# One full `swarmstep bench` run, as BENCHMARKS.md records it: builds the release workspace
# (the bench also starts `swarmstep serve` and `swarmstep-brain`), notes the machine and the load
# average before, every 15 s during and after the run, and keeps the figures and the swarm plot.
#
#   bench/full.sh            # the build, then ~5 min of figures on 2 cores
#
# Writes bench/out/full-<UTC time>.json ({"machine", "load", "figures"}: figures is the object
# `swarmstep bench --json` prints), bench/out/full-<UTC time>.log (the figures for people, each
# line with the load average when it was printed) and docs/bench-swarm.svg.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
cd "$root"
cargo build --release --workspace >&2
bin="${CARGO_TARGET_DIR:-$root/target}/release"
out="$here/out"
mkdir -p "$out"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
log="$out/full-$stamp.log"
loads="$out/full-$stamp.loads"

load() { cut -d' ' -f1-3 /proc/loadavg; }
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
echo "machine: $(nproc) cores, $cpu; start $(date -u +%H:%M:%S) UTC, load $(load)" | tee "$log" >&2
( while sleep 15; do echo "$(date -u +%H:%M:%S) $(load)"; done ) > "$loads" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true' EXIT

"$bin/swarmstep" bench --json --plot docs/bench-swarm.svg 2> >(tee -a "$log" >&2) > "$out/full-$stamp.stdout"
kill $sampler 2>/dev/null || true
echo "end $(date -u +%H:%M:%S) UTC, load $(load)" | tee -a "$log" >&2

samples="$(sed 's/.*/"&"/' "$loads" | paste -sd, -)"
{
  printf '{"machine": {"cores": %s, "cpu": "%s", "kernel": "%s"},\n' "$(nproc)" "$cpu" "$(uname -r)"
  printf ' "load": {"start": "%s", "end": "%s", "samples": [%s]},\n' \
    "$(head -1 "$log" | sed 's/.*load //')" "$(load)" "$samples"
  printf ' "figures": %s}\n' "$(tail -1 "$out/full-$stamp.stdout")"
} > "$out/full-$stamp.json"
rm -f "$out/full-$stamp.stdout" "$loads"
echo "figures: $out/full-$stamp.json, log: $log, plot: docs/bench-swarm.svg" >&2
