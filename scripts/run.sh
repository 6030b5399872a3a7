#!/usr/bin/env bash
# Runs the main job: the default simulated profile (or the profile given), after creating
# .venv and installing what is missing. Extra arguments go to `autobiopsy run`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
PROFILE="${1:-$ROOT/profiles/sim-impedance.yaml}"
[ "$#" -gt 0 ] && shift
cd "$ROOT"
exec "$ROOT/.venv/bin/autobiopsy" run "$PROFILE" "$@"
