#!/usr/bin/env bash
# Runs the checks: ruff, mypy and the test suite, after creating .venv and installing what is
# missing. Extra arguments go to pytest (e.g. `bash scripts/test.sh -k engine`).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
echo "== ruff" >&2
"$ROOT/.venv/bin/ruff" check .
echo "== mypy" >&2
bash "$ROOT/scripts/typecheck.sh"
echo "== pytest" >&2
exec "$ROOT/.venv/bin/python" -m pytest "$@"
