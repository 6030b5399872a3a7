#!/usr/bin/env bash
# Runs the checks: ruff, mypy and the test suite, after creating .venv and installing what is
# missing. Extra arguments go to pytest (e.g. `bash scripts/test.sh -k engine`).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
# The browser tests of the HTML reports use Debian's chromium and chromium-driver (never a
# downloaded browser); installed here when root, else those tests skip with the reason.
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1 \
    && { [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; }; then
  echo "autobiopsy: installing chromium and chromium-driver (browser tests)" >&2
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      chromium chromium-driver; } >/dev/null 2>&1 \
    || echo "autobiopsy: could not install chromium; the browser tests will skip" >&2
fi
echo "== ruff" >&2
"$ROOT/.venv/bin/ruff" check .
echo "== mypy" >&2
bash "$ROOT/scripts/typecheck.sh"
echo "== pytest" >&2
# On every core (pytest-xdist; the suite is CPU-bound, ~12 min serial on 2 cores); a later
# -n N among the arguments wins (`bash scripts/test.sh -n 0` runs it in one process).
exec "$ROOT/.venv/bin/python" -m pytest -n auto "$@"
