# The adapter prompt of style "aggressive" with look-ahead marks: each action marked with what a
# projection a few seconds ahead shows (the look-ahead backend's levels); teacher: lookahead.
extends: adapter-aggressive
scene: lookahead
style: aggressive
