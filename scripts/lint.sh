#!/usr/bin/env bash
# Code quality: formatting (ruff format --check), lint (ruff check) and types (mypy), all
# configured in pyproject.toml. Runs every check, then exits non-zero if any of them failed.
set -uo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
PATHS=(datr_tools tests benchmarks)
status=0

echo "[lint] ruff format --check ${PATHS[*]}"
"$PYTHON" -m ruff format --check "${PATHS[@]}" || status=1
echo "[lint] ruff check ${PATHS[*]}"
"$PYTHON" -m ruff check "${PATHS[@]}" || status=1
echo "[lint] mypy (files from pyproject.toml)"
"$PYTHON" -m mypy || status=1

if [ "$status" -ne 0 ]; then
  echo "[lint] FAILED" >&2
else
  echo "[lint] ok"
fi
exit "$status"
