#!/usr/bin/env bash
# Runs the PD-GS checks against a fresh install; each step fails loudly (non-zero exit):
#   setup.sh (idempotent), ruff, the GPU adapter check (scripts/check_adapter.py: the adapter must
#   exist and be the expected one, lavapipe by default on a machine without a GPU, so that
#   "passed" never means "every GPU test skipped"), then pytest, whose exit status is the script's.
# Usage: bash test.sh [pytest args]. PDGS_EXPECT_ADAPTER=gpu|any|TEXT on other machines.
set -euo pipefail
cd "$(dirname "$0")"
VENV=${PDGS_VENV:-.venv}
bash setup.sh
"$VENV/bin/ruff" check .
# -P: the source folder pdgs/ must not shadow the installed package.
"$VENV/bin/python" -P scripts/check_adapter.py
exec "$VENV/bin/python" -P -m pytest -q "$@"
