# The targets of the default LLM-shaped DQN, each against the env-reward baselines of the same
# seeds (env: the env DQN, ppo: the env PPO). Stated before the headline grid
# (experiments/headline.yml, seeds 30-39) ran. `offline-llmrl compare screens GRID` and
# `offline-llmrl compare targets` read them: each target is reported on the point estimates
# and with P, the share of bootstrap resamples (each cell resampled on its own, as its
# intervals) in which it holds.
#
# A target: text, metric (return_iqm | collision_rate | lane_changes_per_episode), and one of
#   at_most / at_least: a number, or {of: env|ppo, times: k} (k times that baseline's figure)
#   below: env|ppo      the upper end of the cell's interval under the lower end of the
#                       baseline's; P is then P(the cell's figure < the baseline's)
targets:
  - text: "collision rate at most 0.10"
    metric: collision_rate
    at_most: 0.10
  - text: "collision rate's interval below the env DQN's"
    metric: collision_rate
    below: env
  - text: "collision rate at most the env PPO's"
    metric: collision_rate
    at_most: {of: ppo}
  - text: "return IQM at least 1.1x the env DQN's"
    metric: return_iqm
    at_least: {of: env, times: 1.1}
  - text: "lane changes per episode at most 0.6x the env DQN's"
    metric: lane_changes_per_episode
    at_most: {of: env, times: 0.6}
