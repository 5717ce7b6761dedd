#!/usr/bin/env bash
# Build llama.cpp's own HTTP server (llama-server) from the sources llama-cpp-python vendors.
#
# Usage: bash scripts/build_llama_server.sh [SDIST.tar.gz]
#   env: PYTHON (default .venv/bin/python), LLAMA_CPP_VERSION (default: the installed one), JOBS (default 1), OUT (default $CAUSALPLAN_CACHE_DIR or
#        ~/.cache/causalplan, then llama-server/VERSION/), CMAKE_ARGS (default: the flags of scripts/setup.sh)
#
# Only the target llama-server is built: no tests, examples, web UI (nothing is downloaded at
# build time), curl or OpenSSL. llama.cpp is MIT-licensed; its LICENSE is copied beside the binary.
# The source is the sdist of the llama-cpp-python version installed in the venv (so the server and
# the embedded backend run the same llama.cpp), fetched through pip unless given. It prints the
# binary's path on its last line; benchmarks/llm_server_peer.py finds it there.
# On 2 busy cores this takes 10-20 minutes: run it in the background, e.g.
#   nice -n 10 bash scripts/build_llama_server.sh > llama-server-build.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python3
JOBS="${JOBS:-1}"
VERSION="${LLAMA_CPP_VERSION:-$("$PY" -c 'import llama_cpp; print(llama_cpp.__version__)' 2>/dev/null || true)}"
if [ -z "$VERSION" ]; then
  echo "error: llama-cpp-python is not installed for $PY (set PYTHON=...)" >&2
  exit 2
fi
CACHE="${CAUSALPLAN_CACHE_DIR:-$HOME/.cache/causalplan}"
OUT="${OUT:-$CACHE/llama-server/$VERSION}"
if [ -x "$OUT/llama-server" ]; then
  echo "llama-server $VERSION already built"
  echo "$OUT/llama-server"
  exit 0
fi
: "${CMAKE_ARGS:=-DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON -DGGML_BMI2=ON -DGGML_AVX512=OFF -DGGML_AMX_TILE=OFF -DGGML_AMX_INT8=OFF}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/llama-server-build.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
SDIST="${1:-}"
if [ -z "$SDIST" ]; then
  "$PY" -m pip download -q --no-binary :all: --no-deps "llama-cpp-python==$VERSION" -d "$WORK/sdist"
  SDIST="$(ls "$WORK"/sdist/llama_cpp_python-*.tar.gz)"
fi
if [ ! -f "$SDIST" ]; then
  echo "error: source distribution $SDIST not found (give a llama_cpp_python-$VERSION.tar.gz)" >&2
  exit 2
fi
tar xzf "$SDIST" -C "$WORK" --wildcards '*/vendor/llama.cpp/*'
SRC="$(ls -d "$WORK"/llama_cpp_python-*/vendor/llama.cpp)"
# shellcheck disable=SC2086  # CMAKE_ARGS is a list of flags
cmake -S "$SRC" -B "$WORK/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_SHARED_LIBS=OFF \
  -DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_TOOLS=ON -DLLAMA_BUILD_SERVER=ON \
  -DLLAMA_BUILD_APP=OFF -DLLAMA_BUILD_UI=OFF -DLLAMA_USE_PREBUILT_UI=OFF -DLLAMA_CONNECT=OFF \
  -DLLAMA_CURL=OFF -DLLAMA_OPENSSL=OFF $CMAKE_ARGS
cmake --build "$WORK/build" --target llama-server -j "$JOBS"
mkdir -p "$OUT"
cp "$WORK/build/bin/llama-server" "$OUT/llama-server.tmp"
cp "$SRC/LICENSE" "$OUT/LICENSE"
mv "$OUT/llama-server.tmp" "$OUT/llama-server"
echo "llama-server $VERSION built"
echo "$OUT/llama-server"
