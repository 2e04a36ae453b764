#!/usr/bin/env bash
# Print each robot's active colours (bias above I_ina): after training, the division of labour.
# Usage: SWARMSTEP_URL=... ./03-active-colours.sh SESSION
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
ID=${1:?usage: $0 SESSION}

# r1: yellow violet
api GET "/v1/sessions/$ID/robots" | jq -r '.[] | "\(.id): \(.active_colours | join(" "))"'
