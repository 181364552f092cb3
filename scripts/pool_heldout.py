"""One adapter's held-out agreement pooled over several held-out sets, per env and style.

    python scripts/pool_heldout.py --adapter work/highway-135m-mix7.gguf \
        --report results/reported/adapter-by-env/mix4/highway-135m-mix7.report.json \
        --pairs work/pooled7/mix6-states.json --pairs work/pooled7/mix5-states.json \
        --out results/reported/adapter-by-env/mix4/highway-135m-mix7.pooled.json

A fine-tune's own report (``--report``, its ``eval_by_env``) scores the adapter on that run's
held-out states; ``scripts/heldout_pairs.py`` (``--pairs``, its ``--out``) asks it the held-out
states of other runs' work folders. Summed state by state over these sets, each env and style
gets the pooled count, agreement and Wilson 95 % interval; ``--target`` marks the cells below it.
The sets must be disjoint and none a training state of the adapter: that is for the caller to
know (a run's held-out states and the states of the runs after it were drawn with other seeds).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.rewards.amortized import wilson  # noqa: E402


def from_report(path: Path) -> dict[str, dict[str, tuple[int, int]]]:
    """env -> style -> (agree, states) of a fine-tune report's ``eval_by_env``."""
    rep = json.loads(path.read_text())
    if "eval_by_env" not in rep:
        sys.exit(f"{path}: no eval_by_env; pass a decide fine-tune's --report over several envs")
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for env, row in rep["eval_by_env"].items():
        n = int(row["states"])
        out[env] = {v: (round(c["agreement"] * n), n) for v, c in row["styles"].items()}
    return out


def from_pairs(path: Path, adapter: str) -> dict[str, dict[str, tuple[int, int]]]:
    """env -> style -> (agree, states) of one adapter in a ``heldout_pairs.py`` output."""
    res = json.loads(path.read_text())
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for env, row in res["envs"].items():
        for v, cell in row.items():
            if adapter not in cell:
                sys.exit(f"{path}: no answers of {adapter}; it asked "
                         f"{', '.join(k for k in cell if k != 'paired')}")
            out.setdefault(env, {})[v] = (cell[adapter]["agree"], cell[adapter]["states"])
    return out


def pool(sets: list[dict[str, dict[str, tuple[int, int]]]]) -> dict:
    envs = list(dict.fromkeys(e for s in sets for e in s))
    styles = list(dict.fromkeys(v for s in sets for e in s.values() for v in e))
    res: dict = {}
    for env in envs + ["all"]:
        row = res[env] = {}
        for v in styles:
            k = n = 0
            for s in sets:
                for e in (s if env == "all" else [env]):
                    if e in s and v in s[e]:
                        k += s[e][v][0]
                        n += s[e][v][1]
            ci = wilson(k, n)
            row[v] = {"agree": k, "states": n, "agreement": round(k / n, 3) if n else None,
                      "wilson95": [round(ci[0], 3), round(ci[1], 3)] if ci else None}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--adapter", required=True, help="the adapter as heldout_pairs named it")
    ap.add_argument("--report", type=Path, action="append", default=[],
                    help="a fine-tune report of this adapter (repeatable)")
    ap.add_argument("--pairs", type=Path, action="append", default=[],
                    help="a heldout_pairs.py output that asked this adapter (repeatable)")
    ap.add_argument("--target", type=float, default=0.95)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    if not args.report and not args.pairs:
        ap.error("pass at least one --report or --pairs")
    sets = [from_report(p) for p in args.report] + [from_pairs(p, args.adapter) for p in args.pairs]
    res = pool(sets)
    styles = list(next(iter(res.values())))
    print("| env | states | " + " | ".join(s.removeprefix("adapter-") for s in styles) + " |")
    print("| --- | --- |" + " --- |" * len(styles))
    short = []
    for env, row in res.items():
        cells = []
        for v in styles:
            c = row[v]
            mark = c["agreement"] is not None and c["agreement"] < args.target
            if mark and env != "all":
                short.append(f"{env} {v}")
            text = f"{c['agreement']:.3f} [{c['wilson95'][0]:.3f}, {c['wilson95'][1]:.3f}]"
            cells.append(f"**{text}**" if mark else text)
        print(f"| {env} | {row[styles[0]]['states']} | " + " | ".join(cells) + " |")
    print(f"below {args.target}: {', '.join(short) if short else 'none'}")
    out = {"adapter": args.adapter, "sources": [str(p) for p in args.report + args.pairs],
           "target": args.target, "below_target": short, "envs": res}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
