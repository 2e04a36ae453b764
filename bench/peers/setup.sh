#!/usr/bin/env bash
# Create bench/peers/.venv with the two peer simulators, pinned, from PyPI, and check that
# they import. Idempotent: an existing venv is reused and re-checked.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"
py="${PYTHON:-python3}"

"$py" -c 'import sys; assert sys.version_info[:2] >= (3, 10), sys.version' \
  || { echo "setup.sh: needs python3 >= 3.10" >&2; exit 1; }
[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"

# Brian2 2.9.0 is the last release for Python 3.11 (and what pip resolves for it); it needs
# numpy below 2.4. Cython lets Brian2's runtime mode compile its generated code (its default
# target); without it Brian2 falls back to numpy, which is much slower.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  "brian2==2.9.0" "numpy<2.4" "cython" "nest-simulator==3.10.0"

"$venv/bin/python" - <<'PY'
import sys
import brian2, numpy
print(f"python {sys.version.split()[0]}, brian2 {brian2.__version__}, numpy {numpy.__version__}")
import nest  # prints NEST's banner
print(f"nest {nest.__version__}")
PY
