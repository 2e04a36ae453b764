#!/usr/bin/env bash
# Run a session in the background until it has N rewards (default 40), polling its status.
# MAX_TICKS (default 200000, as `swarmstep run`) stops a run whose rewards never come.
# Usage: SWARMSTEP_URL=... ./02-run-to-rewards.sh SESSION [REWARDS]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
ID=${1:?usage: $0 SESSION [REWARDS]}
REWARDS=${2:-40}
MAX_TICKS=${MAX_TICKS:-200000}

api POST "/v1/sessions/$ID/run" "{\"until\": {\"rewards\": $REWARDS}, \"max_ticks\": $MAX_TICKS}" > /dev/null
while :; do
  session=$(api GET "/v1/sessions/$ID")
  [ "$(jq -r .status <<<"$session")" = running ] || break
  jq -r '"tick \(.tick): \(.rewards) rewards"' <<<"$session" >&2
  sleep 0.5
done

# finished: 40 rewards at tick 3187 (reached 40 rewards at tick 3187)
jq -r '"\(.status): \(.rewards) rewards at tick \(.tick) (\(.reason))"' <<<"$session"
[ "$(jq -r .rewards <<<"$session")" -ge "$REWARDS" ]
