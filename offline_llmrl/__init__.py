"""offline-llmrl: RL driving agents whose reward is shaped by a local language model."""

__version__ = "0.1.0"
