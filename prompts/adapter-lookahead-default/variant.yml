# The adapter prompt of style "default" with look-ahead marks: each action marked with what a
# projection a few seconds ahead shows (the look-ahead backend's levels); teacher: lookahead.
extends: adapter-default
scene: lookahead
style: default
