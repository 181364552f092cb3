"""How many labels the reward student needs to copy a backend, on states it never trained on.

    python scripts/student_fidelity.py --backend llama --prompt adapter-default --states 200

Labels ``--states`` scenes from epsilon-random rollouts with the backend (decision cache off),
trains fresh students on the first 50 / 100 / 150 of them and scores each on the rest, against
the backend and against the rules driver of the prompt's style. It also reports how often the
backend itself agrees with that rules driver.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.backends import backend_from_name  # noqa: E402
from offline_llmrl.backends.rules import RulesBackend  # noqa: E402
from offline_llmrl.probe import rollout_scenes  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.rewards.student import RewardStudent, available_mask, scene_features  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="llama")
    ap.add_argument("--prompt", default="adapter-default")
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    template = PromptTemplate.load(args.prompt)
    backend = backend_from_name(args.backend, style=template.style)
    rules = RulesBackend(style=template.style)
    t0 = time.perf_counter()
    rows = []
    for scene, last in rollout_scenes(args.states, args.seed):
        request = template.render(scene, last)
        rows.append((scene_features(scene, last, template.headways), available_mask(scene),
                     backend.decide(request).best, rules.decide(request).best))
    label_s = time.perf_counter() - t0
    held = rows[150:] if len(rows) > 150 else rows[len(rows) // 2:]
    res = {"backend": backend.model_id, "prompt": template.name, "states": len(rows),
           "held_out": len(held), "label_wall_s": round(label_s, 1),
           "backend_vs_rules": round(sum(b == r for _, _, b, r in rows) / len(rows), 4),
           "student": {}}
    for n in (50, 100, 150):
        if n >= len(rows) - len(held) + 1:
            break
        student = RewardStudent("fidelity", seed=args.seed)
        for x, mask, best, _ in rows[:n]:
            student.add(x, mask, best, None)
        student.fit(steps=300)
        preds = [student.predict(x, m).best for x, m, _, _ in held]
        res["student"][n] = {
            "vs_backend": round(sum(p == b for p, (_, _, b, _) in zip(preds, held, strict=True))
                                / len(held), 4),
            "vs_rules": round(sum(p == r for p, (_, _, _, r) in zip(preds, held, strict=True))
                              / len(held), 4)}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
