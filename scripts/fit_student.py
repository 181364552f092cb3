"""Fit the reward student shipped for the bundled model under one prompt, on its own labels.

    python scripts/fit_student.py --prompt adapter-lookahead-default --states 3000
    python scripts/fit_student.py --prompt adapter-lookahead-default --mode two   (next-best)
    python scripts/fit_student.py --prompt adapter-lookahead-conservative \
        --adapter highway-135m-mix.gguf --envs highway-fast-v0,merge-v0,roundabout-v0,...

The bundled model is fixed, so its reward student can be fit once and shipped: an amortized run
then pays a faithful reward from its first step instead of an untrained student's guess. This
labels ``--states`` states with the backend (through the decision cache, so a refit is free on
a machine that labelled them once), from episodes of the training env driven three ways (random
actions, the rules driver with 30 % random actions, and a driver that mostly speeds up, so the
fast, close states a learning agent meets are there), split by episode: the student is fit on
the first 80 % of the episodes and scored on the rest. ``--envs`` takes the episodes from
several envs in turn (the mix adapter's student: the scenarios' states with their goals);
``--adapter`` names the adapter the bundled model runs with (default: the one shipped for the
prompt), as a run's ``llm.options.adapter`` does. It writes
``models/students/<identity hash>.pt`` and ``.report.json`` beside it. ``--mode two`` fits the
student of the next-best reward, which asks the model for its answer and a second one: the
student learns both, and the report scores the second answer too.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.actions import ACTIONS, env_action_index  # noqa: E402
from offline_llmrl.backends import backend_from_name  # noqa: E402
from offline_llmrl.backends.rules import RulesBackend  # noqa: E402
from offline_llmrl.cache import CachedBackend, DecisionCache  # noqa: E402
from offline_llmrl.config import llm_options  # noqa: E402
from offline_llmrl.env import make_raw_env  # noqa: E402
from offline_llmrl.paths import cache_path  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.rewards.amortized import student_identity  # noqa: E402
from offline_llmrl.rewards.student import (  # noqa: E402
    RewardStudent,
    available_mask,
    feature_spec,
    n_features,
    scene_features,
    shipped_name,
)
from offline_llmrl.scene import Scene  # noqa: E402

DRIVERS = ("random", "rules-eps", "faster")


def episodes(n_states: int, seed: int, env_ids: list[str], template: PromptTemplate):
    """(episode index, scene, last action) of seeded episodes until ``n_states`` are seen,
    the envs of ``env_ids`` in turn."""
    rng = random.Random(seed)
    rules = RulesBackend(style=template.style)
    envs = [make_raw_env(e) for e in env_ids]
    seen, ep = 0, 0
    try:
        while seen < n_states:
            driver = DRIVERS[ep % len(DRIVERS)]
            env = envs[ep % len(envs)]
            acts = env_action_index(env)  # the env's own indices: the intersection has three
            env.reset(seed=seed * 100_000 + ep)
            last, done = "IDLE", False
            while not done and seen < n_states:
                scene = Scene.from_env(env)
                yield ep, scene, last
                seen += 1
                if driver == "random" or (driver == "rules-eps" and rng.random() < 0.3):
                    a = rng.choice(scene.available_actions)
                elif driver == "faster":
                    a = "FASTER" if rng.random() < 0.6 else rng.choice(scene.available_actions)
                else:
                    a = rules.decide(template.render(scene, last)).best
                _, _, term, trunc, _ = env.step(acts[a])
                last, done = a, term or trunc
            ep += 1
    finally:
        for env in envs:
            env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prompt", default="adapter-lookahead-default")
    ap.add_argument("--states", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--envs", "--env", dest="envs", default="highway-fast-v0",
                    help="comma-separated envs whose episodes are labelled in turn")
    ap.add_argument("--adapter", default=None,
                    help="the adapter the model runs with (default: the prompt's shipped one)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fit-steps", type=int, default=1500)
    ap.add_argument("--mode", choices=("one", "two"), default="one",
                    help="one: the answer (absolute, combined); two: the answer and a second "
                    "one (next-best)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1]
                    / "models" / "students")
    args = ap.parse_args()
    template = PromptTemplate.load(args.prompt)
    # the shipped adapter that learned the prompt, as a training run picks it
    env_ids = [e.strip() for e in args.envs.split(",") if e.strip()]
    options = llm_options("llama", template.name, {
        "n_threads": args.threads, **({"adapter": args.adapter} if args.adapter else {})})
    backend = CachedBackend(backend_from_name("llama", style=template.style, **options),
                            DecisionCache(cache_path()))
    identity = student_identity(backend, template, args.mode)
    t0 = time.perf_counter()
    rows = []
    for i, (ep, scene, last) in enumerate(episodes(args.states, args.seed, env_ids, template)):
        d = backend.decide(template.render(scene, last, args.mode))
        if d.valid:
            rows.append((ep, scene_features(scene, last, *feature_spec(template)),
                         available_mask(scene), d.best,
                         d.second if args.mode == "two" else None))
        if (i + 1) % 250 == 0:
            print(f"{i + 1} states labelled, {time.perf_counter() - t0:.0f} s", flush=True)
    label_s = time.perf_counter() - t0
    cut = int(0.8 * (rows[-1][0] + 1))
    if cut == 0:
        sys.exit(f"error: {len(rows)} states come from {rows[-1][0] + 1} episode(s), too few to "
                 "hold any out; raise --states (3000 is the shipped students')")
    train = [r for r in rows if r[0] < cut]
    held = [r for r in rows if r[0] >= cut]
    student = RewardStudent(identity, seed=args.seed, n_features=n_features(template))
    for _, x, mask, best, second in train:
        student.add(x, mask, best, second)
    student.fit(steps=args.fit_steps)
    preds = [student.predict(x, m) for _, x, m, _, _ in held]
    agree = sum(p.best == r[3] for p, r in zip(preds, held, strict=True)) / len(held)
    confident = [(p, r[3]) for p, r in zip(preds, held, strict=True)
                 if p.confidence >= 0.9 and p.disagreement == 0]
    shares = {a: round(sum(r[3] == a for r in rows) / len(rows), 4) for a in ACTIONS}
    args.out.mkdir(parents=True, exist_ok=True)
    name = shipped_name(identity)
    student.save(args.out / name)
    report = {
        "identity": identity, "file": name, "prompt": template.name,
        "states": len(rows), "train_states": len(train), "held_out_states": len(held),
        "episodes": rows[-1][0] + 1, "held_out_from_episode": cut,
        "drivers": list(DRIVERS),
        **({"env_id": env_ids[0]} if len(env_ids) == 1 else {"env_ids": env_ids}),
        "seed": args.seed,
        "fit_steps": args.fit_steps, "label_wall_s": round(label_s, 1),
        "held_out_agreement": round(agree, 4),
        "held_out_confident_share": round(len(confident) / len(held), 4),
        "held_out_confident_agreement": (round(sum(p.best == b for p, b in confident)
                                               / len(confident), 4) if confident else None),
        "answer_shares": shares,
        "mode": args.mode,
        **({"held_out_second_agreement": round(
            sum(p.second == r[4] for p, r in zip(preds, held, strict=True)) / len(held), 4)}
           if args.mode == "two" else {}),
        "command": " ".join(["python", "scripts/fit_student.py", *sys.argv[1:]]),
    }
    (args.out / name).with_suffix(".report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
