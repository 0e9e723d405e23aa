#!/usr/bin/env bash
# One command from a fresh clone: set everything up (.venv, torch 2.13.0 first) and run the main job,
# a short ERPPO + DSA training on the paper preset whose results land in results/demo/.
# Extra arguments go to `python -m sb3_erppo.demo` (e.g. --timesteps 100000 -o results/quick).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m sb3_erppo.demo "$@"
