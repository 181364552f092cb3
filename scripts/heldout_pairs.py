"""Two or more adapters on the same held-out states of a fine-tune's work folder, state by state.

    python scripts/heldout_pairs.py work/finetune-mix3 \
        --adapters highway-135m-lookahead.gguf,work/highway-135m-mix3.gguf --envs highway-fast-v0

A fine-tune's own report gives one adapter's agreement with its teacher on its held-out states;
this asks each adapter the same prompts on those states (the folder's ``run.json``), so the
figures are paired: per env and style, each adapter's agreement with a Wilson 95 % interval, and
for the first two adapters the states only one of them gets right (the discordant pairs an
exact McNemar test reads). The teacher is the folder's (its key's ``teacher``), in each
prompt's style. Each state's previous action is drawn by its index in the env's list, as
``probe`` draws it, the same for every adapter. ``--misses`` writes every state an adapter gets
wrong, with its prompt's scene text, its answer and the teacher's, to read what it misses.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.backends.llama import LlamaBackend  # noqa: E402
from offline_llmrl.experiments.stats import mcnemar_exact  # noqa: E402
from offline_llmrl.finetune.data import make_teachers  # noqa: E402
from offline_llmrl.finetune.pipeline import WORK_FILE, read_work  # noqa: E402
from offline_llmrl.models import default_model_path  # noqa: E402
from offline_llmrl.probe import drawn_last, offered_actions, probe  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.rewards.amortized import wilson as interval  # noqa: E402


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """``amortized.wilson``, rounded to 3 places; [0, 1] for no states."""
    ci = interval(k, n, z)
    return [0.0, 1.0] if ci is None else [round(ci[0], 3), round(ci[1], 3)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work", type=Path, help="a fine-tune's --work-dir (its run.json)")
    ap.add_argument("--adapters", required=True,
                    help="comma-separated: paths or shipped adapters' file names")
    ap.add_argument("--envs", default=None, help="comma-separated env ids (default: every env)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    ap.add_argument("--misses", type=Path, default=None,
                    help="write the states an adapter gets wrong here (JSON)")
    args = ap.parse_args(argv)
    path = args.work / WORK_FILE
    saved = read_work(args.work)
    if saved is None:
        sys.exit(f"{path} not found: pass the --work-dir of a finished fine-tune")
    key, _, held, _ = saved
    envs = args.envs.split(",") if args.envs else list(dict.fromkeys(e for e, _ in held))
    unknown = sorted(set(envs) - {e for e, _ in held})
    if unknown:
        sys.exit(f"no held-out state of {', '.join(unknown)} in {path}; "
                 f"it holds {', '.join(sorted({e for e, _ in held}))}")
    variants = list(key["styles"])
    teachers = make_teachers(variants, key["teacher"], key["teacher_prompt"],
                             key["teacher_options"] or None)
    adapters = args.adapters.split(",")
    answers: dict[str, dict[str, dict[str, list[tuple[str, str]]]]] = {}
    ids = {}
    for adapter in adapters:
        backend = LlamaBackend(default_model_path(), n_threads=args.threads, adapter=adapter)
        ids[adapter] = backend.model_id
        answers[adapter] = {}
        for env in envs:
            scenes = [s for e, s in held if e == env]
            answers[adapter][env] = {}
            for v in variants:
                rec: list[tuple[str, str]] = []
                probe(backend, scenes, PromptTemplate.load(v), teacher=teachers[v], record=rec)
                answers[adapter][env][v] = rec
        del backend
    res: dict = {"work": str(args.work), "teacher": key["teacher"], "backends": ids,
                 "machine": f"{platform.processor() or platform.machine()}, "
                            f"{args.threads} threads", "envs": {}}
    for env in envs:
        row = res["envs"][env] = {}
        for v in variants:
            cell = row[v] = {}
            right = {}
            for a in adapters:
                rec = answers[a][env][v]
                right[a] = [x == y for x, y in rec]
                k = sum(right[a])
                cell[a] = {"states": len(rec), "agree": k, "agreement": round(k / len(rec), 3),
                           "wilson95": wilson(k, len(rec))}
            if len(adapters) >= 2:
                a, b = adapters[:2]
                only_a = sum(x and not y for x, y in zip(right[a], right[b], strict=True))
                only_b = sum(y and not x for x, y in zip(right[a], right[b], strict=True))
                cell["paired"] = {f"only {a}": only_a, f"only {b}": only_b,
                                  "mcnemar_exact_p": round(mcnemar_exact(only_a, only_b), 3)}
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    if args.misses:
        args.misses.parent.mkdir(parents=True, exist_ok=True)
        args.misses.write_text(json.dumps(misses(held, envs, variants, answers), indent=1) + "\n")
    return 0


def misses(held: list, envs: list[str], variants: list[str],
           answers: dict[str, dict[str, dict[str, list[tuple[str, str]]]]]) -> list[dict]:
    """Each (adapter, env, style, state) where the adapter's answer is not the teacher's: the
    state's index in the env's list, both answers and the user text of its prompt (the previous
    action drawn as ``probe`` draws it)."""
    out = []
    for env in envs:
        scenes = [s for e, s in held if e == env]
        actions = offered_actions(scenes)
        for v in variants:
            template = PromptTemplate.load(v)
            for adapter, by_env in answers.items():
                for i, (got, want) in enumerate(by_env[env][v]):
                    if got != want:
                        user = template.render(scenes[i], drawn_last(i, actions))
                        user = user.messages[-1]["content"]
                        out.append({"adapter": adapter, "env": env, "style": v, "state": i,
                                    "answer": got, "teacher": want, "text": user})
    return out


if __name__ == "__main__":
    raise SystemExit(main())
