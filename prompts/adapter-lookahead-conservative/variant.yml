# The adapter prompt of style "conservative" with look-ahead marks: each action marked with what a
# projection a few seconds ahead shows (the look-ahead backend's levels); teacher: lookahead.
extends: adapter-conservative
scene: lookahead
style: conservative
