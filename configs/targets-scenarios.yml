# The scenario target: on merge-v0, roundabout-v0, exit-v0 and intersection-v0 the LLM-shaped
# DQN (the bundled model through the default amortized reward) reaches the scenario's goal at
# least as often as the env DQN of the same scenario and seeds, crashes no more often, and
# returns at least 0.9x. Success is each episode's `success` (offline_llmrl.junction.success:
# the merge passed, the ring left by an exit, the exit taken, the intersection crossed).
#   offline-llmrl compare targets X=GRID:<scenario>-llm --env E=GRID:<scenario>-env \
#       --targets configs/targets-scenarios.yml
# Read beside each target the interval of the difference (`offline-llmrl compare pools`).
targets:
  - text: "success rate at least the env DQN's"
    metric: success_rate
    at_least: {of: env}
  - text: "collision rate at most the env DQN's"
    metric: collision_rate
    at_most: {of: env}
  - text: "return IQM at least 0.9x the env DQN's"
    metric: return_iqm
    at_least: {of: env, times: 0.9}
