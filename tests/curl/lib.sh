# Sourced by the scripts here: the server's URL, and `api`, a curl call that fails loudly.
# Copy it along with the scripts, or replace `api METHOD PATH [JSON]` by the plain curl call:
#   curl -sS -X METHOD "$URL$PATH" -H 'Content-Type: application/json' -d JSON
URL=${SWARMSTEP_URL:-http://127.0.0.1:8080}

# api METHOD PATH [JSON]: print the response body; on an error status, print the server's
# message (`{"error": {"code", "message"}}`) to stderr and fail.
api() {
  local method=$1 path=$2 body=${3-} out status
  local args=(-sS -X "$method" -w '\n%{http_code}')
  if [ -n "$body" ]; then
    args+=(-H 'Content-Type: application/json' -d "$body")
  fi
  out=$(curl "${args[@]}" "$URL$path") || return 1
  status=${out##*$'\n'}
  out=${out%$'\n'*}
  if [ "$status" -ge 400 ]; then
    echo "$method $path: HTTP $status: $(jq -r '.error.message // .' <<<"$out" 2>/dev/null || echo "$out")" >&2
    return 1
  fi
  printf '%s\n' "$out"
}
