#!/usr/bin/env bash
# Sets up the study on a fresh Debian machine with Python 3.11: the system library
# open3d needs, Chromium for the browser tests (optional), a virtual environment in
# .venv, torch (the CPU build unless L2G_TORCH_INDEX names another), the pinned packages
# and l2g itself.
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

# Headless Chromium photographs the meshcat pages and `dvc plots` pages in the tests
# (they skip without it); the report's figures, Figure 5.1's included, need no browser.
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing chromium (the browser tests)"
    apt-get install -y -q chromium >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; } \
      || echo "setup: could not install chromium; the browser tests will skip" >&2
  else
    echo "setup: optional: sudo apt-get install -y chromium  (the browser tests)" >&2
  fi
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
PIP=(.venv/bin/python -m pip)
"${PIP[@]}" install -q --upgrade pip

# torch first, explicitly, so that requirements.txt's pin finds it satisfied: PyPI's own
# torch for Linux is a CUDA build of several GB.  In order: the index in L2G_TORCH_INDEX
# (a GPU user's choice, e.g. https://download.pytorch.org/whl/cu126: the line PyTorch's
# install page gives for the CUDA version); a build pip finds without any index (its
# configured find-links, a local wheelhouse); else the CPU build from PyTorch's own CPU
# index, as PyTorch's install page gives it.  A torch already in .venv at the pin stays
# (to change builds: rm -rf .venv first).  L2G_SETUP_DRY_RUN=1 prints the choice and stops.
TORCH=$(grep -E '^torch==' requirements.txt)
TORCH_CPU_INDEX=https://download.pytorch.org/whl/cpu
installed=$(.venv/bin/python -c "import importlib.metadata as m; print(m.version('torch'))" 2>/dev/null || true)
if [ -n "$installed" ] && [ "${installed%%+*}" = "${TORCH#torch==}" ]; then
  torch_cmd=()
  echo "setup: torch $installed already in .venv"
elif [ -n "${L2G_TORCH_INDEX:-}" ]; then
  torch_cmd=(install -q "$TORCH" --index-url "$L2G_TORCH_INDEX")
elif "${PIP[@]}" install -q --dry-run --no-index --no-deps "$TORCH" >/dev/null 2>&1; then
  torch_cmd=(install -q --no-index --no-deps "$TORCH")  # the local build; its dependencies
                                                       # come with requirements.txt below
else
  torch_cmd=(install -q "$TORCH" --index-url "$TORCH_CPU_INDEX")
fi
if [ "${L2G_SETUP_DRY_RUN:-0}" = 1 ]; then
  echo "setup (dry run): ${torch_cmd[*]:-nothing for torch}, then install -q -r requirements.txt"
  exit 0
fi
if [ ${#torch_cmd[@]} -gt 0 ]; then
  echo "setup: pip ${torch_cmd[*]}"
  "${PIP[@]}" "${torch_cmd[@]}"
fi
"${PIP[@]}" install -q -r requirements.txt
"${PIP[@]}" install -q --no-deps -e .
.venv/bin/python -m ipykernel install --sys-prefix --name python3 >/dev/null
echo "setup: done (.venv ready)"
