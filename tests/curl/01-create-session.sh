#!/usr/bin/env bash
# Create a session of the paper's first experiment and print its id.
# Usage: SWARMSTEP_URL=http://127.0.0.1:8080 ./01-create-session.sh [PRESET] [SEED]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
PRESET=${1:-paper-sim1}
SEED=${2:-1}

api POST /v1/sessions "{\"preset\": \"$PRESET\", \"seed\": $SEED}" | jq -r .id
