#!/usr/bin/env bash
# swarmstep's neuron-update figure next to Brian2's and NEST's on the same workload, in one
# run on one machine, then the table (Markdown) on stdout; the raw JSON stays in bench/peers/out/.
#
#   bench/peers/run.sh            # ~5 min on 2 cores; QUICK=1 for a seconds-long smoke run (not figures)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="$here/out"
py="$here/.venv/bin/python"
mkdir -p "$out"
rm -f "$out"/*.json

"$here/setup.sh" >&2
export OMP_NUM_THREADS=1 PYNEST_QUIET=1

cd "$root"
cargo build --release -p swarmstep-server >&2
cargo build --release -p swarmstep-sdk --example peer_workload >&2
bin="${CARGO_TARGET_DIR:-$root/target}/release"
"$bin/examples/peer_workload" > "$out/peer_workload.json"

if [ "${QUICK:-0}" = 1 ]; then
  ours=("$bin/swarmstep" bench --only neurons --json --quick)
  b2=(--steps-1 2 --steps-1000 1 --calls-1 5 --calls-1000 2 --loop-budget-s 5
      --standalone-steps-1 10 --standalone-steps-1000 1)
  ne=(--steps-1 2 --steps-1000 1 --calls-1 5 --calls-1000 2 --loop-budget-s 5)
else
  ours=("$bin/swarmstep" bench --only neurons --json)
  b2=()
  ne=()
fi

load_start="$(cut -d' ' -f1-3 /proc/loadavg)"
echo "== swarmstep (before the peers)" >&2
"${ours[@]}" > "$out/swarmstep-before.json"
cd "$here"
echo "== Brian2, runtime mode" >&2
"$py" brian2_izh.py --workload "$out/peer_workload.json" "${b2[@]}" > "$out/brian2.json" \
  || echo "Brian2 runtime failed" >&2
for n in 1 1000; do
  echo "== Brian2, C++ standalone, $n brain(s)" >&2
  "$py" brian2_izh.py --workload "$out/peer_workload.json" --standalone --brains "$n" "${b2[@]}" \
    > "$out/brian2-standalone-$n.json" || echo "Brian2 standalone failed" >&2
done
echo "== NEST" >&2
"$py" nest_izh.py --workload "$out/peer_workload.json" "${ne[@]}" > "$out/nest.json" \
  || echo "NEST failed" >&2
cd "$root"
echo "== swarmstep (after the peers)" >&2
"${ours[@]}" > "$out/swarmstep-after.json"

{
  echo "Machine: $(getconf _NPROCESSORS_ONLN) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//'),"\
       "load average $load_start at the start, $(cut -d' ' -f1-3 /proc/loadavg) at the end;"\
       "$(date -u '+%Y-%m-%d %H:%M UTC')"
  echo
  "$py" "$here/table.py" "$out"
} | tee "$out/table.md"
