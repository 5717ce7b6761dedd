#!/usr/bin/env bash
# Run the whole test suite, slow integration tests included (what CI runs).
# Installs the test extras first if .venv lacks any of them (e.g. after `bash scripts/setup.sh`,
# which installs without them): scripts/missing_extras.py compares .venv with pyproject's `dev`.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ] || ! .venv/bin/python scripts/missing_extras.py dev; then
  echo "installing the test extras (bash scripts/setup.sh dev)"
  bash scripts/setup.sh dev
fi
exec .venv/bin/python -m pytest -q "$@"
