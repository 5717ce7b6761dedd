#!/usr/bin/env bash
# Set up causalplan in ./.venv.   Usage: bash scripts/setup.sh [EXTRAS]   (default: all)
#
# llama-cpp-python is compiled from source by pip. The default build detects the CPU
# natively; on machines whose CPU advertises AMX that the VM does not allow, the result
# crashes with "Illegal instruction" (ggml_backend_amx_mul_mat). These flags turn native
# detection off (AVX2/FMA kept) and skip the multimodal library: ~7 min instead of ~20,
# and the wheel is cached by pip, so later installs are fast. Override by setting
# CMAKE_ARGS yourself (e.g. CMAKE_ARGS="-DGGML_NATIVE=ON" on your own machine).
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS="${1:-all}"
: "${CMAKE_ARGS:=-DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON -DGGML_BMI2=ON -DGGML_AVX512=OFF -DGGML_AMX_TILE=OFF -DGGML_AMX_INT8=OFF -DLLAVA_BUILD=OFF}"
export CMAKE_ARGS
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
LOG=.venv/pip-install.log
if ! .venv/bin/python -m pip install -q -e ".[${EXTRAS}]" >"$LOG" 2>&1; then
  grep -v "^WARNING: Location" "$LOG" || true
  echo "error: pip install failed (full log: $LOG)" >&2
  exit 1
fi
grep -v -e "^WARNING: Location" -e "^ *$" "$LOG" | tail -5 || true
echo "causalplan installed in .venv (extras: ${EXTRAS})"
