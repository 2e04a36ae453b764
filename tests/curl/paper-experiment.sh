#!/usr/bin/env bash
# The paper's first experiment end to end with curl alone: create paper-sim1, run it to 40
# rewards, print the division of labour, punish r1, read a neuron, summarise.
# Usage: SWARMSTEP_URL=http://127.0.0.1:8080 ./paper-experiment.sh [SEED]
set -euo pipefail
HERE=$(dirname "${BASH_SOURCE[0]}")
source "$HERE/lib.sh"

ID=$("$HERE/01-create-session.sh" paper-sim1 "${1:-1}")
echo "session $ID"
"$HERE/02-run-to-rewards.sh" "$ID" 40
"$HERE/03-active-colours.sh" "$ID"
"$HERE/04-punish.sh" "$ID" r1
"$HERE/05-read-neuron.sh" "$ID" r1 V1_blue blue
api GET "/v1/sessions/$ID/summary" | jq -r '"division of labour: \(.division_of_labour), state hash \(.state_hash)"'
