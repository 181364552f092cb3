"""Your own Stable-Baselines3 loop on the LLM-shaped reward of ``offline-llmrl train``.

    python examples/sb3_loop.py --backend rules --timesteps 2000
    python examples/sb3_loop.py --backend llama --timesteps 2000   # the bundled model, amortized

``make_env`` gives the env ``train`` trains on (the reward student included for a model
backend); ``DeferredLabels`` writes the answers that arrive after their step into the replay
buffer, as ``train`` does; ``evaluate`` plays the held-out evaluation episodes.
"""

from __future__ import annotations

import argparse

from stable_baselines3 import DQN

import offline_llmrl


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backend", default="rules")
    p.add_argument("--reward", default="combined")
    p.add_argument("--timesteps", type=int, default=2000)
    p.add_argument("--episodes", type=int, default=5, help="evaluation episodes (the protocol: 50)")
    p.add_argument("--duration", type=int, default=None, help="highway-env episode length [s]")
    args = p.parse_args(argv)

    env_config = {"duration": args.duration} if args.duration else None
    env = offline_llmrl.make_env("highway-fast-v0", backend=args.backend, reward=args.reward,
                                 env_config=env_config)
    model = DQN("MlpPolicy", env, learning_starts=min(200, args.timesteps // 2),
                policy_kwargs={"net_arch": [64, 64]}, seed=0, verbose=0)
    model.learn(args.timesteps, callback=offline_llmrl.DeferredLabels([env]))
    env.close()
    result = offline_llmrl.evaluate(model, "highway-fast-v0", episodes=args.episodes,
                                    env_config=env_config)
    print(f"eval return {result['mean_env_reward']:.2f}, collisions {result['collision_rate']:.2f}"
          f" ({result['episodes']} episodes from seed {result['eval_seed']})")
    return result


if __name__ == "__main__":
    main()
