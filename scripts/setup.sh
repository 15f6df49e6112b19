#!/usr/bin/env bash
# Sets up the study on a fresh Debian machine with Python 3.11: the system library
# open3d needs, Chromium for figure screenshots (optional), a virtual environment in
# .venv, the pinned packages and l2g itself.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! /sbin/ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing libusb-1.0 (needed by open3d)"
    apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null; }
  else
    echo "setup: open3d needs libusb-1.0; run:  sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

# Figure 5.1's PNG is a screenshot of its meshcat page by headless Chromium; without it
# the report draws a labelled matplotlib preview instead (and the browser test skips).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing chromium (screenshots of the 3-D figures)"
    apt-get install -y -q chromium >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; } \
      || echo "setup: could not install chromium; figures fall back to matplotlib previews" >&2
  else
    echo "setup: optional: sudo apt-get install -y chromium  (screenshots of the 3-D figures)" >&2
  fi
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
.venv/bin/python -m pip install -q --no-deps -e .
.venv/bin/python -m ipykernel install --sys-prefix --name python3 >/dev/null
echo "setup: done (.venv ready)"
