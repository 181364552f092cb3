"""offline-llmrl: RL driving agents whose reward is shaped by a local language model."""

import os

# llama.cpp's OpenMP threads spin while waiting; beside torch and the env on few cores that
# spinning starves the other threads (measured 7x slower prefill), so they sleep instead.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
