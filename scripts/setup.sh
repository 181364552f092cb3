#!/usr/bin/env bash
# Idempotent set-up: .venv with the package and its extras, llama-cpp-python built once with
# portable CPU flags (a native build crashes in ggml's AMX kernels on some Xeons) and reused
# from a wheel cache, and the bundled model in models/.
# OFFLINE_LLMRL_CUDA=1 (with nvcc on PATH) builds llama-cpp-python with CUDA instead, for
# `--gpu-layers N`; that wheel has a cache folder of its own, so the two builds never mix.
# torch: the CPU build, torch==$OFFLINE_LLMRL_TORCH+cpu (default 2.13.0), into a venv that has
# no torch yet. pyproject.toml takes any torch SB3 does (>=2.3,<3), and PyPI's Linux wheel is
# the CUDA build (several GB of nvidia-* libraries); the CPU wheels carry a +cpu local version,
# in a local wheel folder (pip's find-links) or on PyTorch's CPU index
# ($OFFLINE_LLMRL_TORCH_INDEX). A torch already in the venv, of any build, is kept; with
# OFFLINE_LLMRL_CUDA=1 pip picks torch itself (PyPI's CUDA build).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
LLAMA_VERSION=0.3.36
WHEELS=${OFFLINE_LLMRL_WHEELS:-$HOME/.cache/offline-llmrl/wheels}
EXTRAS=${OFFLINE_LLMRL_EXTRAS:-llama,test,envpool}
TORCH_VERSION=${OFFLINE_LLMRL_TORCH:-2.13.0}
TORCH_INDEX=${OFFLINE_LLMRL_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}

[ -x .venv/bin/python ] || "$PY" -m venv .venv
SITE=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
BUILD=cpu LLAMA_WHEELS=$WHEELS
CMAKE_FLAGS="-DGGML_NATIVE=OFF -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON"
if [ "${OFFLINE_LLMRL_CUDA:-0}" = 1 ]; then
  if command -v nvcc >/dev/null 2>&1; then
    BUILD=cuda LLAMA_WHEELS=$WHEELS/cuda
    CMAKE_FLAGS="$CMAKE_FLAGS -DGGML_CUDA=on"
  else
    echo "OFFLINE_LLMRL_CUDA=1, but nvcc is not on PATH: llama-cpp-python is built for the CPU" >&2
  fi
fi
# a set-up that finds everything in place takes seconds: the stamp records what was installed
# (pyproject.toml, the llama build, the Python, the extras); a change to the first three, or an
# extra not installed yet, reinstalls
STAMP=.venv/.offline-llmrl-setup
# line 1: what must match; line 2: the extras installed (a set-up asking for fewer skips too)
BASE="$(sha256sum pyproject.toml | cut -d' ' -f1) build=$BUILD llama=$LLAMA_VERSION $(.venv/bin/python -VV | head -1)"
installed_covers() {  # every extra asked for is on the stamp's second line
  [ -f "$STAMP" ] && [ "$(head -1 "$STAMP")" = "$BASE" ] || return 1
  local have=",$(sed -n 2p "$STAMP"),"
  local e
  for e in ${EXTRAS//,/ }; do
    case "$have" in *",$e,"*) ;; *) return 1 ;; esac
  done
}
# byte-code for every installed module, written once: with PYTHONDONTWRITEBYTECODE set (as on
# these machines) Python never writes the .pyc files an import would, so each process compiled
# torch, SB3 and highway-env from source again (12.0 s to import them, 4.0 s from byte-code:
# scripts/bench_bytecode.py); pip install --no-compile skips them too. Tests, pip and
# setuptools are left out, and a file that only parses on a newer Python (torch's py312 tests).
BYTECODE=.venv/.offline-llmrl-bytecode
compile_bytecode() {
  .venv/bin/python -m compileall -q -j 0 -x '(/tests?/|/pip/|/setuptools/|py312_intrinsics)' \
    "$SITE" >/dev/null || echo "some modules could not be byte-compiled; they compile on import" >&2
  touch "$BYTECODE"
}
if installed_covers && [ -x .venv/bin/offline-llmrl ]; then
  [ -f "$BYTECODE" ] || compile_bytecode
  .venv/bin/offline-llmrl models fetch >/dev/null
  echo "set-up done (already in place): .venv/bin/offline-llmrl"
  exit 0
fi
# pip keeps the extras an earlier set-up installed: the stamp keeps them too
KEEP=""
if [ -f "$STAMP" ] && [ "$(head -1 "$STAMP")" = "$BASE" ]; then KEEP=$(sed -n 2p "$STAMP"); fi
rm -f "$STAMP"
.venv/bin/python -m pip install -q --upgrade pip
mkdir -p "$LLAMA_WHEELS"
llama_wheel() { ls "$LLAMA_WHEELS"/llama_cpp_python-"$LLAMA_VERSION"-*.whl 2>/dev/null | head -1; }
if [ -z "$(llama_wheel)" ]; then
  echo "building llama-cpp-python $LLAMA_VERSION for $BUILD (once; CPU: about 5 minutes on 2 cores)"
  CMAKE_ARGS="$CMAKE_FLAGS" CMAKE_BUILD_PARALLEL_LEVEL="$(nproc)" \
    .venv/bin/python -m pip wheel -q --no-deps "llama-cpp-python==$LLAMA_VERSION" -w "$LLAMA_WHEELS"
fi
has_torch() { .venv/bin/python -c 'import importlib.metadata as m; m.version("torch")' >/dev/null 2>&1; }
if [ "$BUILD" = cpu ] && [ "$(uname -s)" = Linux ] && ! has_torch; then
  CPU_TORCH="torch==$TORCH_VERSION+cpu"
  # local wheels and the configured indexes first (no network where a wheel folder has it)
  .venv/bin/python -m pip install -q --no-compile "$CPU_TORCH" 2>/dev/null \
    || .venv/bin/python -m pip install -q --no-compile "$CPU_TORCH" --extra-index-url "$TORCH_INDEX" \
    || { echo "error: no $CPU_TORCH wheel in pip's wheel folders or on $TORCH_INDEX; set" \
              "OFFLINE_LLMRL_TORCH to a version that has one (or OFFLINE_LLMRL_TORCH_INDEX), or" \
              "install torch into .venv first" >&2; exit 2; }
fi
# --no-compile: pip compiles every file one at a time (a fresh set-up: 218 s with it); the
# byte-code is written below instead, on every core, leaving out what is never imported
.venv/bin/python -m pip install -q --no-compile --find-links "$LLAMA_WHEELS" -e ".[$EXTRAS]"
# the venv may hold the other build from an earlier set-up (same name and version): swap it
LIB=$SITE/llama_cpp/lib
if [ -d "$LIB" ]; then
  HAS=cpu
  if ls "$LIB"/libggml-cuda* >/dev/null 2>&1; then HAS=cuda; fi
  if [ "$HAS" != "$BUILD" ]; then
    echo "replacing the $HAS build of llama-cpp-python by the $BUILD build"
    .venv/bin/python -m pip install -q --no-deps --force-reinstall "$(llama_wheel)"
  fi
fi
compile_bytecode
.venv/bin/offline-llmrl models fetch >/dev/null
printf '%s\n%s\n' "$BASE" "$(echo "${KEEP:+$KEEP,}$EXTRAS" | tr ',' '\n' | sort -u | paste -sd,)" > "$STAMP"
echo "set-up done: .venv/bin/offline-llmrl"
