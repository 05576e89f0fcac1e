#!/usr/bin/env bash
# One-time set-up of DATR Tools on a fresh Debian machine: the system library open3d needs,
# the pinned Python requirements and the package itself (editable). Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "[setup] installing Debian's libusb-1.0-0 (needed by open3d)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq libusb-1.0-0 libgl1 libegl1
fi
"$PYTHON" -m pip install -q -r environment.txt
"$PYTHON" -m pip install -q --no-deps --no-build-isolation -e .
"$PYTHON" -c "import open3d, pyvista, torch, datr_tools; print('[setup] ok: datr_tools', datr_tools.__version__, '| torch', torch.__version__, '| open3d', open3d.__version__)"
