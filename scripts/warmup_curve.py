"""How many warm-up labels a reward student needs: its held-out agreement against the label count.

    python scripts/warmup_curve.py --teacher lookahead --prompt adapter-lookahead-conservative \
        --counts 50,100,200,400,800,1600 --held-out 500 --json

A teacher backend (a deterministic driver, which answers in microseconds, standing in for a
model's labels; or ``--teacher llama``, the bundled model, through the decision cache) labels
states sampled from rollouts exactly as ``train``'s warm-up samples them (``probe.sample_states``,
seeded by the training seed), and a student is warmed up on the first N of them by the
labeller's own ``warm_up`` (fitted on four fifths, scored on the fifth, fitted on all). Each
student is then scored on held-out states from another seed. The figure is the agreement with
its 95 % Wilson interval per N, for ``--seeds`` training seeds; ``DEFAULT_WARMUP`` in
``offline_llmrl/rewards/settings.py`` is read from it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.backends import backend_from_name  # noqa: E402
from offline_llmrl.cache import CachedBackend, DecisionCache  # noqa: E402
from offline_llmrl.config import llm_options  # noqa: E402
from offline_llmrl.paths import cache_path  # noqa: E402
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.rewards.amortized import AmortizedLabeller, wilson  # noqa: E402
from offline_llmrl.rewards.student import RewardStudent, n_features  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--teacher", default="lookahead")
    ap.add_argument("--prompt", default="adapter-lookahead-conservative")
    ap.add_argument("--counts", default="50,100,200,400,800,1600")
    ap.add_argument("--held-out", type=int, default=500)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--held-out-seed", type=int, default=7777)
    ap.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    template = PromptTemplate.load(a.prompt)
    backend = backend_from_name(a.teacher, style=template.style,
                                **llm_options(a.teacher, template.name, {}))
    if a.teacher not in ("rules", "lookahead"):
        backend = CachedBackend(backend, DecisionCache(cache_path()))
    counts = [int(c) for c in a.counts.split(",")]
    held_scenes = sample_states(a.held_out, seed=a.held_out_seed)
    held = [template.render(s, None, "one") for s in held_scenes]
    held_answers = [backend.decide(r).best for r in held]
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        scenes = sample_states(max(counts), seed=seed)
        requests = [template.render(s, None, "one") for s in scenes]
        for n in counts:
            student = RewardStudent("curve", seed=seed, n_features=n_features(template))
            lab = AmortizedLabeller(backend, student, template, seed=seed)
            lab.warm_up(requests[:n], progress=False)
            feats = [lab._features(r) for r in held]
            agree = sum(student.predict(x, m).best == b
                        for (x, m), b in zip(feats, held_answers, strict=True))
            lab.close()
            lo, hi = wilson(agree, len(held))
            rows.append({"seed": seed, "labels": n, "held_out": len(held),
                         "agreement": round(agree / len(held), 4), "ci95": [round(lo, 4),
                                                                            round(hi, 4)],
                         "warmup_fifth_agreement": lab.warmup["held_out_agreement"],
                         "shown_faithful": lab.warmup["faithful"]})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    summary = []
    for n in counts:
        r = [x for x in rows if x["labels"] == n]
        summary.append({"labels": n, "mean_agreement": round(sum(x["agreement"] for x in r)
                                                             / len(r), 4),
                        "min_agreement": min(x["agreement"] for x in r),
                        "shown_faithful": sum(x["shown_faithful"] for x in r), "seeds": len(r)})
    report = {"teacher": a.teacher, "prompt": a.prompt, "held_out_seed": a.held_out_seed,
              "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "rows": rows, "summary": summary}
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=2))
    if a.json:
        print(json.dumps(report, indent=2))
    else:
        for s in summary:
            print(f"{s['labels']:>5} labels: held-out agreement {s['mean_agreement']:.3f} "
                  f"(lowest {s['min_agreement']:.3f}), shown faithful on {s['shown_faithful']} "
                  f"of {s['seeds']} seeds")


if __name__ == "__main__":
    main()
