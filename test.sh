#!/usr/bin/env bash
# Runs the PD-GS test suite against a fresh install: setup.sh first (idempotent), then pytest.
# Usage: bash test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")"
bash setup.sh
exec .venv/bin/python -m pytest -q "$@"
