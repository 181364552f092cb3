# The paper's rules with a compact scene (a few lines, per-action safety): for small local models,
# whose cost is the tokens of the scene.
extends: paper
scene: compact
