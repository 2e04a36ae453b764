#!/usr/bin/env bash
# Download a session's export (the files `swarmstep run --out DIR` writes) into DIR.
# Usage: SWARMSTEP_URL=... ./06-export.sh SESSION DIR
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
ID=${1:?usage: $0 SESSION DIR}
DIR=${2:?usage: $0 SESSION DIR}
mkdir -p "$DIR"

api GET "/v1/sessions/$ID/export" | jq -r '.[] | "\(.file) \(.url)"' |
  while read -r file path; do
    curl -sS --fail-with-body -o "$DIR/$file" "$URL$path"
    echo "$DIR/$file"
  done
