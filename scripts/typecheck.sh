#!/usr/bin/env bash
# mypy over the autobiopsy package. The package is assembled from three folders by a
# setuptools package-dir mapping that mypy cannot follow, so this mirrors the installed
# layout as a tree of symlinks in .typecheck/ and checks that.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TREE="$ROOT/.typecheck"
rm -rf "$TREE"; mkdir -p "$TREE/autobiopsy"
for entry in "$ROOT"/framework/*; do
  ln -s "$entry" "$TREE/autobiopsy/$(basename "$entry")"
done
ln -s "$ROOT/plugins" "$TREE/autobiopsy/plugins"
ln -s "$ROOT/hardware" "$TREE/autobiopsy/hardware"
cd "$ROOT"
MYPYPATH="$TREE" "$ROOT/.venv/bin/mypy" --config-file "$ROOT/pyproject.toml" \
  -p autobiopsy "$@"
