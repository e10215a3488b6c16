#!/usr/bin/env bash
# Install semloc into ./.venv: the system library open3d needs, torch (pinned, first), semloc itself.
set -euo pipefail
cd "$(dirname "$0")"

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "open3d needs the system library libusb-1.0 (Debian/Ubuntu: sudo apt-get install libusb-1.0-0;" \
         "Fedora: sudo dnf install libusb1; macOS: brew install libusb); install it and run again." >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# torch first and pinned: any later requirement on torch is then satisfied by this build
# instead of pulling a multi-GB CUDA build.
# TORCH_INDEX=https://download.pytorch.org/whl/cpu: the CPU build where the configured index has the CUDA one (PyPI, Linux)
.venv/bin/python -m pip install -q torch==2.13.0 ${TORCH_INDEX:+--index-url "$TORCH_INDEX"}
.venv/bin/python -m pip install -q -e '.[test,ray]'   # ray: optional for users (executor=ray), tested here
# compile the numba kernels once (RANSAC, matching, PatchMatch's cost; numba caches them) instead of in the first query
# (tests/test_install_warmup.py: build-map and localize then compile nothing)
.venv/bin/python -c "from semloc.plugins import warm_kernels; warm_kernels()"
echo "semloc installed in $(pwd)/.venv (activate with: . .venv/bin/activate)"
