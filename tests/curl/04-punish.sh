#!/usr/bin/env bash
# Punish a robot (signal -1) at the next tick, step one tick so it is delivered, and print the
# robot's biases before and after.
# Usage: SWARMSTEP_URL=... ./04-punish.sh SESSION [ROBOT]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
ID=${1:?usage: $0 SESSION [ROBOT]}
ROBOT=${2:-r1}
biases() {
  api GET "/v1/sessions/$ID/robots/$ROBOT" |
    jq -r '[.bias | to_entries[] | "\(.key)=\(.value * 100 | round / 100)"] | join(" ")'
}

echo "before: $(biases)"
# punished r1 at tick 3187 (value -1)
api POST "/v1/sessions/$ID/signals" "{\"value\": -1, \"robots\": [\"$ROBOT\"]}" |
  jq -r '"punished \(.robots | join(",")) at tick \(.tick) (value \(.value))"'
# delivered at tick 3187
api POST "/v1/sessions/$ID/step" '{"ticks": 1}' |
  jq -r '.events[] | select(.type == "signal") | "delivered at tick \(.tick)"'
echo "after: $(biases)"
