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

# env-llm: the env's own reward, less c for each step the agent overrides the LLM's answer. It is
# never more than the env reward, so it does not pay an episode for lasting, as every step of the
# combined reward (a sigmoid, > 0) does: where the env's goal ends the episode (intersection-v0's
# arrival) the combined reward pays the agent for putting it off. c = 0.5: a step off the answer
# costs half what the intersection pays a step at top speed, a tenth of its crash penalty.
env-llm:
  c: 0.5
