#!/usr/bin/env bash
# One-time set-up of DATR Tools on a fresh Debian machine: the system libraries open3d needs,
# Debian's chromium and its driver (the notebooks' browser test), the pinned Python requirements,
# the package itself (editable) and the git filter that strips notebook outputs at commit time.
# Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
APT_PACKAGES=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || APT_PACKAGES+=(libusb-1.0-0 libgl1 libegl1)  # open3d
{ [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; } || APT_PACKAGES+=(chromium chromium-driver)  # tests/browser
if [ ${#APT_PACKAGES[@]} -gt 0 ]; then
  echo "[setup] installing Debian packages: ${APT_PACKAGES[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq "${APT_PACKAGES[@]}"
fi
"$PYTHON" -m pip install -q -r environment.txt
"$PYTHON" -m pip install -q --no-deps --no-build-isolation -e .
# Strip notebook outputs when they are committed (.gitattributes: *.ipynb filter=nbstripout):
# a participant's run notebooks stay clean in git, and JupyterLab's autosave never breaks a test.
if git rev-parse --git-dir >/dev/null 2>&1; then
  git config filter.nbstripout.clean "\"$("$PYTHON" -c 'import sys; print(sys.executable)')\" -m nbstripout"
  git config filter.nbstripout.smudge cat
  git config filter.nbstripout.required true
  git config diff.ipynb.textconv "\"$("$PYTHON" -c 'import sys; print(sys.executable)')\" -m nbstripout -t"
fi
"$PYTHON" -c "import open3d, pyvista, torch, datr_tools, trame_pyvista, jupyterlab, selenium; print('[setup] ok: datr_tools', datr_tools.__version__, '| torch', torch.__version__, '| open3d', open3d.__version__, '| jupyterlab', jupyterlab.__version__)"
