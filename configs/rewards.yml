# The combined reward's weights: sigmoid(a * speed term - b * collision + c * LLM term), the speed
# term scaled to [0, 1] over the env's reward_speed_range. A run's --a/--b/--c (or an experiment
# cell's reward.weights) replace these, and its summary.json records the weights it trained with.
#
# c = 3, not the paper's equal weights (a = b = c = 1): in the safety screens (20k steps on
# EnvPool, 5 seeds x 50 held-out episodes on highway-env, results/reported/safety-screens/) the
# LLM weight was the lever. c = 3 cut the bundled model's DQN collision rate from 0.408 to 0.196
# (c = 5: 0.212); the collision weight b = 4 did not (0.472). Pass --c 1 for the paper's weights.
combined:
  a: 1.0
  b: 1.0
  c: 3.0
