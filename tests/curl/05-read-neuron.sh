#!/usr/bin/env bash
# Read one neuron of a robot's brain, with its membrane-potential trace over the last step, and
# list the neurons of one colour module.
# Usage: SWARMSTEP_URL=... ./05-read-neuron.sh SESSION [ROBOT] [NEURON] [MODULE]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
ID=${1:?usage: $0 SESSION [ROBOT] [NEURON] [MODULE]}
ROBOT=${2:-r1}
NEURON=${3:-V1_blue}
MODULE=${4:-blue}

# V1_blue (vision, module blue): v=-65.2 mV, bias 20, 131 spikes in all, trace of 1200 samples
api GET "/v1/sessions/$ID/robots/$ROBOT/neurons/$NEURON" |
  jq -r '"\(.name) (\(.role), module \(.module // "-")): v=\(.v * 10 | round / 10) mV, bias \(.bias * 100 | round / 100), \(.spikes_total) spikes in all, trace of \(.trace | length) samples"'
# module blue: TLC_blue TRC_blue V0_blue V1_blue V2_blue TaN_blue
api GET "/v1/sessions/$ID/robots/$ROBOT/neurons?module=$MODULE" |
  jq -r --arg m "$MODULE" '"module \($m): \([.neurons[].name] | join(" "))"'
