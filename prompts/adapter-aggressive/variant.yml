# Compact scene with a one-line style, short so the LoRA adapter trains on few tokens; teacher: rules style "aggressive".
extends: compact
scene: compact
style: aggressive
