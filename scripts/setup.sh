#!/usr/bin/env bash
# Idempotent set-up: .venv with the package and its extras, llama-cpp-python built once with
# portable CPU flags (a native build crashes in ggml's AMX kernels on some Xeons) and reused
# from a wheel cache, and the bundled model in models/.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
LLAMA_VERSION=0.3.36
WHEELS=${OFFLINE_LLMRL_WHEELS:-$HOME/.cache/offline-llmrl/wheels}
EXTRAS=${OFFLINE_LLMRL_EXTRAS:-llama,test}

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
mkdir -p "$WHEELS"
if ! ls "$WHEELS"/llama_cpp_python-"$LLAMA_VERSION"-*.whl >/dev/null 2>&1; then
  echo "building llama-cpp-python $LLAMA_VERSION (once; about 5 minutes on 2 cores)"
  CMAKE_ARGS="-DGGML_NATIVE=OFF -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON" \
  CMAKE_BUILD_PARALLEL_LEVEL="$(nproc)" \
    .venv/bin/python -m pip wheel -q --no-deps "llama-cpp-python==$LLAMA_VERSION" -w "$WHEELS"
fi
.venv/bin/python -m pip install -q --find-links "$WHEELS" -e ".[$EXTRAS]"
.venv/bin/offline-llmrl models fetch >/dev/null
echo "set-up done: .venv/bin/offline-llmrl"
