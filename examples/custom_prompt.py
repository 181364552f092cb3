"""A prompt variant of your own: a folder with the parts it changes and a ``variant.yml``.

    python examples/custom_prompt.py --out my-prompt --steps 20
    offline-llmrl describe --seed 3 --steps 2 --prompt my-prompt     # the whole prompt
    offline-llmrl train --backend llama --prompt my-prompt ...       # train with it

A variant folder holds any of ``system.txt``, ``rules.txt``, ``cautions.txt``,
``format_one.txt``, ``format_two.txt``, ``last_action.txt``, ``examples.txt``; the files it
lacks come from the variant it ``extends:`` (else ``paper``). ``variant.yml`` also names the
scene text (``scene: paper | compact | lookahead``) and the driving ``style:`` whose headways the
rules backend (and the compact scene's safety marks) use. Here: the paper's prompt with
truck-driver rules, the compact scene and the conservative style.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import offline_llmrl
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene

RULES = """There are several rules you need to follow when you drive a heavy truck on a highway:
1. Keep at least three seconds to the car in front of you; brake early.
2. Stay in the rightmost free lane; change lane only to pass a much slower car.
3. Never accelerate when the car ahead is close."""

VARIANT = """# a truck driver's rules on the paper's prompt
extends: paper
scene: compact
style: conservative
"""


def write_variant(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rules.txt").write_text(RULES + "\n")
    (folder / "variant.yml").write_text(VARIANT)
    return folder


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("my-prompt"), help="the variant's folder")
    p.add_argument("--backend", default="rules")
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args(argv)

    folder = write_variant(args.out)
    template = PromptTemplate.load(folder)
    print(f"variant {template.name!r}: style {template.style}, scene {template.scene_format}")

    env = offline_llmrl.make_env("highway-fast-v0", backend=args.backend, reward="combined",
                                 prompt=str(folder))
    env.reset(seed=3)
    request = template.render(Scene.from_env(env), None)
    print(request.messages[-1]["content"])  # the scene part, as the backend reads it
    agreed = total = 0
    for _ in range(args.steps):
        _, _, terminated, truncated, info = env.step(1)  # IDLE; the reward says how it was judged
        agreed += info.get("llm_best") == "IDLE"
        total += 1
        if terminated or truncated:
            env.reset()
    env.close()
    print(f"the backend's first choice was IDLE on {agreed} of {total} steps")
    return {"style": template.style, "scene": template.scene_format, "steps": total,
            "agreed": agreed}


if __name__ == "__main__":
    main()
