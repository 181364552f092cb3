#!/usr/bin/env bash
# The test command: set-up, the browser the report test needs, the layer contracts, the docs
# site, the suite on every core (pytest-xdist).
#   bash scripts/test.sh          the default tier: every test not marked slow
#   bash scripts/test.sh --slow   only the tests marked slow (after the default tier: CI runs both)
#   bash scripts/test.sh --all    everything (or OFFLINE_LLMRL_TESTS=all)
# Further arguments go to pytest, e.g. `bash scripts/test.sh -k fastsim`.
set -euo pipefail
cd "$(dirname "$0")/.."
TIER=${OFFLINE_LLMRL_TESTS:-default}
case "${1:-}" in
  --all) TIER=all; shift ;;
  --slow) TIER=slow; shift ;;
esac
case "$TIER" in
  default) MARK=(-m "not slow") ;;
  slow) MARK=(-m slow) ;;
  all) MARK=() ;;
  *) echo "OFFLINE_LLMRL_TESTS=$TIER: use default, slow or all" >&2; exit 2 ;;
esac
OFFLINE_LLMRL_EXTRAS=${OFFLINE_LLMRL_EXTRAS:-llama,test,envpool,openai,server,transformers,video,ray,docs} \
  bash scripts/setup.sh
# one worker per core, at most 4 (each runs one llama.cpp and one torch thread: tests/conftest.py)
WORKERS=${OFFLINE_LLMRL_TEST_WORKERS:-$(n=$(nproc); echo $((n < 4 ? n : 4)))}
if [ "$TIER" != slow ]; then  # the slow tier follows the default one, which ran these checks
  if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) \
      || echo "chromium could not be installed; the report browser test will be skipped"
  fi
  # the layers of offline_llmrl/ point one way (contracts in pyproject.toml): a new circle fails here
  .venv/bin/lint-imports --no-cache
  # the docs site (docs/, mkdocs.yml) builds with no warning: no broken link or anchor, every API
  # page renders. Not -q: in mkdocs 1.6 it hides the warnings from --strict, which then passes.
  if [ ! -x .venv/bin/mkdocs ]; then
    echo "mkdocs is missing: add docs to OFFLINE_LLMRL_EXTRAS (the default set has it)" >&2; exit 1
  fi
  SITE=$(mktemp -d)
  if ! NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict -d "$SITE" >"$SITE.log" 2>&1; then
    cat "$SITE.log"; rm -rf "$SITE" "$SITE.log"; echo "mkdocs build --strict failed" >&2; exit 1
  fi
  rm -rf "$SITE" "$SITE.log"
fi
exec .venv/bin/python -m pytest -q -n "$WORKERS" --dist loadgroup "${MARK[@]}" "$@"
