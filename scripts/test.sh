#!/usr/bin/env bash
# Run the whole test suite, slow integration tests included (what CI runs).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash scripts/setup.sh dev
exec .venv/bin/python -m pytest -q "$@"
