"""A proxy objective of your own: what the user wants from a whole episode, judged Yes or No.

    python examples/custom_objective.py --out my-objective --episodes 3
    offline-llmrl train --reward proxy --objective my-objective --backend rules ...
    offline-llmrl train --reward proxy --objective my-objective --backend llama ...  # a model judge

An objective is a folder: ``task.txt`` (what the agent does), ``objective.txt`` (what the user
wants, with labelled example episodes), ``question.txt`` ("Did the agent ...? Answer Yes or
No.") and, for the ``rules`` judge, ``rule.yml``: the thresholds of the transparent rule it
applies. ``{min_headway_s}`` and the other thresholds may be written into the text, so the
prompt and the rule never disagree. An ``objective.yml`` may name an objective it
``extends:`` (the files this folder lacks come from there) and the episode text the judge
reads (``episode: timeline | compact | marked``). Here: a calm-driving objective that extends
the shipped ``conservative`` one (its task and question) with its own objective and rule.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import offline_llmrl
from offline_llmrl.rewards.objectives import Objective

OBJECTIVE = """The user wants calm driving: never collide, at most {max_lane_changes_per_min} \
lane changes per minute, a headway under {min_headway_s} s for at most {max_close_steps} steps \
in a row, and a mean speed of at least {min_mean_speed_mph} mph."""

RULE = """allow_collision: false
min_headway_s: 1.5
max_close_steps: 1
max_lane_changes_per_min: 2
min_mean_speed_mph: 40
"""


def write_objective(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "objective.txt").write_text(OBJECTIVE + "\n")
    (folder / "rule.yml").write_text(RULE)
    (folder / "objective.yml").write_text("extends: conservative\nepisode: timeline\n")
    return folder


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("my-objective"), help="the objective's folder")
    p.add_argument("--backend", default="rules", help="the judge: rules, or a model backend")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--duration", type=int, default=None, help="highway-env episode length [s]")
    args = p.parse_args(argv)

    folder = write_objective(args.out)
    objective = Objective.load(folder)
    print(objective.objective)
    env_config = {"duration": args.duration} if args.duration else None
    env = offline_llmrl.make_env("highway-fast-v0", backend=args.backend, reward="proxy",
                                 objective=str(folder), env_config=env_config)
    verdicts = []
    for episode in range(args.episodes):
        env.reset(seed=episode)
        done = False
        while not done:  # IDLE all the way: a calm driver, if nobody cuts in
            _, reward, terminated, truncated, info = env.step(1)
            done = terminated or truncated
        env.collect_late(block=True)  # a model judge answers in a worker thread
        proxy = info.get("proxy")
        if proxy is not None:
            verdicts.append(proxy["verdict"])
            why = "; ".join(proxy["reasons"] or [])
            print(f"episode {episode}: {proxy['verdict']} (paid {reward:.1f})"
                  + (f": {why}" if why else ""))
    env.close()
    return {"objective": objective.name, "verdicts": verdicts}


if __name__ == "__main__":
    main()
