#!/usr/bin/env bash
# Creates .venv (if missing) with torch 2.13.0 first, so no CUDA build of torch is pulled in,
# then installs sb3-erppo in editable mode with the given extras (default: test,zoo,bench).
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-test,zoo,bench}"
python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[${extras}]"
