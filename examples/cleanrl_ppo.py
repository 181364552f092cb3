"""A cleanrl-style PPO loop in plain torch on the LLM-shaped reward (single file, no cleanrl).

    python examples/cleanrl_ppo.py --backend rules --total-timesteps 4096
    python examples/cleanrl_ppo.py --backend llama --total-timesteps 4096   # amortized, 5 % budget

The loop is cleanrl's ``ppo.py`` (rollout, GAE, clipped surrogate, value loss, entropy bonus)
for one env. The one addition an LLM-shaped reward asks for: an answer that arrives after its
step (the reward student's LLM calls, a proxy verdict) is handed out by
``env.take_corrections()`` as ``(step_id, delta)``, where ``step_id`` is ``env.t`` after that
step; before computing advantages the loop waits for the rollout's last answers and adds each
``delta`` to its step's reward.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

import offline_llmrl


def layer(i: int, o: int, std: float = np.sqrt(2)) -> nn.Linear:
    lin = nn.Linear(i, o)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, 0.0)
    return lin


class Agent(nn.Module):
    def __init__(self, n_obs: int, n_actions: int, hidden: int = 64) -> None:
        super().__init__()
        self.critic = nn.Sequential(layer(n_obs, hidden), nn.Tanh(), layer(hidden, hidden),
                                    nn.Tanh(), layer(hidden, 1, std=1.0))
        self.actor = nn.Sequential(layer(n_obs, hidden), nn.Tanh(), layer(hidden, hidden),
                                   nn.Tanh(), layer(hidden, n_actions, std=0.01))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        dist = Categorical(logits=self.actor(x))
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), self.critic(x)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backend", default="rules")
    p.add_argument("--reward", default="combined")
    p.add_argument("--total-timesteps", type=int, default=4096)
    p.add_argument("--num-steps", type=int, default=256, help="steps per rollout")
    p.add_argument("--learning-rate", type=float, default=5e-4)
    p.add_argument("--gamma", type=float, default=0.8)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--num-minibatches", type=int, default=4)
    p.add_argument("--update-epochs", type=int, default=4)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=5, help="evaluation episodes (the protocol: 50)")
    p.add_argument("--duration", type=int, default=None, help="highway-env episode length [s]")
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)

    env_config = {"duration": args.duration} if args.duration else None
    env = offline_llmrl.make_env("highway-fast-v0", backend=args.backend, reward=args.reward,
                                 seed=args.seed, env_config=env_config)
    n_obs = int(np.prod(env.observation_space.shape))
    agent = Agent(n_obs, int(env.action_space.n))
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    n = args.num_steps
    obs = torch.zeros((n, n_obs))
    actions = torch.zeros(n, dtype=torch.long)
    logprobs, rewards, dones, values = (torch.zeros(n) for _ in range(4))
    batch_size = n
    minibatch_size = max(1, batch_size // args.num_minibatches)

    o, _ = env.reset(seed=args.seed)
    next_obs = torch.as_tensor(o, dtype=torch.float32).flatten()
    next_done = torch.tensor(0.0)
    iterations = max(1, args.total_timesteps // n)
    returns_seen: list[float] = []
    for iteration in range(1, iterations + 1):
        frac = 1.0 - (iteration - 1.0) / iterations
        optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        where: dict[int, int] = {}  # the env's step id -> its row in this rollout
        for step in range(n):
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            o, reward, terminated, truncated, info = env.step(action.item())
            rewards[step] = float(reward)
            where[env.t] = step  # the id of the step just taken
            if "episode_stats" in info:
                returns_seen.append(info["episode_stats"]["env_return"])
            next_done = torch.tensor(float(terminated or truncated))
            if terminated or truncated:
                o, _ = env.reset()
            next_obs = torch.as_tensor(o, dtype=torch.float32).flatten()
            for step_id, delta in env.take_corrections():  # late answers of earlier steps
                if step_id in where:
                    rewards[where[step_id]] += delta
        env.collect_late(block=True)  # every reward of the rollout final before GAE
        for step_id, delta in env.take_corrections():
            if step_id in where:
                rewards[where[step_id]] += delta

        with torch.no_grad():  # generalized advantage estimation
            next_value = agent.value(next_obs).reshape(1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = 0.0
            for t in reversed(range(n)):
                nextnonterminal = 1.0 - (next_done if t == n - 1 else dones[t + 1])
                nextvalues = next_value if t == n - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                advantages[t] = lastgaelam
            returns = advantages + values

        idx = np.arange(batch_size)
        for _ in range(args.update_epochs):
            np.random.shuffle(idx)
            for start in range(0, batch_size, minibatch_size):
                mb = idx[start:start + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.action_and_value(obs[mb], actions[mb])
                ratio = (newlogprob - logprobs[mb]).exp()
                mb_adv = advantages[mb]
                if len(mb) > 1:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio, -mb_adv * ratio.clamp(
                    1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue.flatten() - returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
    env.close()

    def policy(o: np.ndarray) -> int:
        with torch.no_grad():
            x = torch.as_tensor(o, dtype=torch.float32).flatten()
            return int(agent.actor(x).argmax())

    result = offline_llmrl.evaluate(policy, "highway-fast-v0", episodes=args.episodes,
                                    env_config=env_config)
    print(f"{len(returns_seen)} training episodes; eval return {result['mean_env_reward']:.2f}, "
          f"collisions {result['collision_rate']:.2f}")
    return result


if __name__ == "__main__":
    main()
