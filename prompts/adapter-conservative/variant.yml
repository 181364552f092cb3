# Compact scene with a one-line style, short so the LoRA student trains on few tokens; teacher: rules style "conservative".
extends: compact
scene: compact
style: conservative
