#!/usr/bin/env bash
# The test command: set-up, the browser the report test needs, the layer contracts, the suite.
set -euo pipefail
cd "$(dirname "$0")/.."
OFFLINE_LLMRL_EXTRAS=${OFFLINE_LLMRL_EXTRAS:-llama,test,openai,server,transformers,video,ray} \
  bash scripts/setup.sh
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) \
    || echo "chromium could not be installed; the report browser test will be skipped"
fi
# the layers of offline_llmrl/ point one way (contracts in pyproject.toml): a new circle fails here
.venv/bin/lint-imports --no-cache
exec .venv/bin/python -m pytest -q "$@"
