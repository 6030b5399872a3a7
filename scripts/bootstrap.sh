#!/usr/bin/env bash
# Creates .venv at the repository root when missing and installs autobiopsy with the pinned
# dependency set (constraints.txt), plus the system library open3d and pyrealsense2 need.
# Sourced by scripts/run.sh and scripts/test.sh; safe to run again (it only does what is missing).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"

need_libusb() {
  # open3d and pyrealsense2 link against libusb-1.0 (Debian/Ubuntu package libusb-1.0-0).
  if ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0'; then return 1; fi
  for d in /usr/lib /usr/lib64 /lib /usr/lib/x86_64-linux-gnu /usr/lib/aarch64-linux-gnu; do
    [ -e "$d/libusb-1.0.so.0" ] && return 1
  done
  return 0
}

if need_libusb; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "autobiopsy: installing the system library libusb-1.0-0 (needed by open3d)" >&2
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "autobiopsy: open3d needs the system library libusb-1.0. Run:" >&2
    echo "    sudo apt-get install -y libusb-1.0-0" >&2
    exit 3
  fi
fi

if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)'; then
  echo "autobiopsy: Python 3.11 or newer is needed (found $("$PY" --version 2>&1))." >&2
  exit 3
fi

STAMP="$VENV/.autobiopsy-installed"
WANT="$(cat "$ROOT/pyproject.toml" "$ROOT/constraints.txt" 2>/dev/null | cksum | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ]; then
  echo "autobiopsy: creating $VENV" >&2
  "$PY" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
  echo "autobiopsy: installing dependencies into .venv (first run takes a minute or two)" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
  "$VENV/bin/python" -m pip install -q -c "$ROOT/constraints.txt" -e "$ROOT[dev,hardware,ray]" \
    -e "$ROOT/docs/examples/autobiopsy-example-plugin"
  echo "$WANT" > "$STAMP"
fi
