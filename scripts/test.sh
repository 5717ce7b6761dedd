#!/usr/bin/env bash
# Run the whole test suite, slow integration tests included (what CI runs).
# First the system parts the tests use (scripts/system_deps.sh: PostgreSQL server binaries, Chromium and
# chromedriver; where it cannot install them it says why, and the suite's closing lines name each group of
# tests skipped). Then the test extras, if .venv lacks any of them (e.g. after `bash scripts/setup.sh`,
# which installs without them): scripts/missing_extras.py compares .venv with pyproject's `dev`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system_deps.sh
if [ ! -x .venv/bin/python ] || ! .venv/bin/python scripts/missing_extras.py dev; then
  echo "installing the test extras (bash scripts/setup.sh dev)"
  bash scripts/setup.sh dev
fi
exec .venv/bin/python -m pytest -q "$@"
