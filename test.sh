#!/usr/bin/env bash
# Runs the PD-GS test suite against a fresh install: setup.sh first (idempotent), then pytest.
# Usage: bash test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")"
bash setup.sh
# -P: the source folder pdgs/ must not shadow the installed package.
exec .venv/bin/python -P -m pytest -q "$@"
