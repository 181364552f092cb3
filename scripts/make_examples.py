"""Write worked examples (scene and the rules teacher's answer) into a prompt variant's
``examples.txt``, which sits in the cached fixed prefix and so costs no time per call.

    python scripts/make_examples.py --variant compact-fewshot --per-action 2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.backends.rules import RulesBackend  # noqa: E402
from offline_llmrl.paths import data_dir  # noqa: E402
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate, describe_compact  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", default="compact-fewshot")
    ap.add_argument("--per-action", type=int, default=2)
    ap.add_argument("--seed", type=int, default=12345, help="apart from the probe's seeds")
    args = ap.parse_args()
    template = PromptTemplate.load(args.variant)
    teacher = RulesBackend(style=template.style)
    wanted: dict[str, list[str]] = {}
    for scene in sample_states(600, args.seed):
        best = teacher.decide(template.render(scene, "IDLE")).best
        if len(wanted.setdefault(best, [])) < args.per_action:
            wanted[best].append(f"Scene:\n{describe_compact(scene)}\nAnswer: "
                                f'{{"decision": "{best}"}}')
    examples = [e for i in range(args.per_action) for a in sorted(wanted)
                for e in wanted[a][i:i + 1]]
    out = data_dir("prompts") / args.variant / "examples.txt"
    out.write_text("Examples of good decisions:\n\n" + "\n\n".join(examples) + "\n")
    print(f"{out}: {len(examples)} examples")


if __name__ == "__main__":
    main()
