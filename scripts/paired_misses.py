"""Two adapters, each read alone on the same held-out sets, compared state by state.

    python scripts/paired_misses.py --env highway-fast-v0 \
        --set A/mix9-states.json,A/mix9-misses.json,B/mix9-highway.json,B/mix9-highway-misses.json \
        --set ...

``scripts/heldout_pairs.py`` asks several adapters in one run and pairs the first two; where
each was asked in a run of its own (``--out`` and ``--misses`` of each), this pairs them
afterwards. A ``--set`` is four files: adapter A's output and misses, then adapter B's, on the
same work folder's held-out states. A state is named by its index in the env's list, which
does not depend on ``--envs``, so the two runs' states are the same ones. Summed over the sets,
per style: each adapter's agreement, the states only one of them gets right and the exact
McNemar p of those discordant pairs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.experiments.stats import mcnemar_exact  # noqa: E402
from offline_llmrl.rewards.amortized import wilson  # noqa: E402


def one_adapter(path: Path, env: str) -> tuple[str, dict[str, int]]:
    """The one adapter a heldout_pairs output asked, and its states per style on ``env``."""
    res = json.loads(path.read_text())
    if env not in res["envs"]:
        sys.exit(f"{path}: no {env}; it holds {', '.join(res['envs'])}")
    adapters = list(res["backends"])
    if len(adapters) != 1:
        sys.exit(f"{path} asked {len(adapters)} adapters; pass a run of one adapter")
    (a,) = adapters
    return a, {v: cell[a]["states"] for v, cell in res["envs"][env].items()}


def wrong(path: Path, adapter: str, env: str) -> dict[str, set[int]]:
    """style -> the indices of the states ``adapter`` got wrong on ``env``."""
    out: dict[str, set[int]] = {}
    for m in json.loads(path.read_text()):
        if m["env"] == env and m["adapter"] == adapter:
            out.setdefault(m["style"], set()).add(int(m["state"]))
    return out


def paired(sets: list[list[Path]], env: str) -> dict:
    names: tuple[str, str] | None = None
    tot: dict[str, dict[str, int]] = {}
    for a_out, a_miss, b_out, b_miss in sets:
        a, a_n = one_adapter(a_out, env)
        b, b_n = one_adapter(b_out, env)
        if a_n != b_n:
            sys.exit(f"{a_out} and {b_out} hold other states of {env}: {a_n} against {b_n}")
        if names and names != (a, b):
            sys.exit(f"{a_out}: adapters {a}, {b}, not {names[0]}, {names[1]}")
        names = (a, b)
        wa, wb = wrong(a_miss, a, env), wrong(b_miss, b, env)
        for v, n in a_n.items():
            t = tot.setdefault(v, {"states": 0, "a": 0, "b": 0, "only_a": 0, "only_b": 0})
            x, y = wa.get(v, set()), wb.get(v, set())
            t["states"] += n
            t["a"] += n - len(x)
            t["b"] += n - len(y)
            t["only_a"] += len(y - x)
            t["only_b"] += len(x - y)
    assert names is not None
    res = {"env": env, "a": names[0], "b": names[1], "styles": {}}
    for v, t in tot.items():
        n = t["states"]
        ca, cb = wilson(t["a"], n), wilson(t["b"], n)
        res["styles"][v] = {
            **t, "a_agreement": round(t["a"] / n, 3), "b_agreement": round(t["b"] / n, 3),
            "a_wilson95": [round(c, 3) for c in ca], "b_wilson95": [round(c, 3) for c in cb],
            "mcnemar_exact_p": round(mcnemar_exact(t["only_a"], t["only_b"]), 4)}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", required=True)
    ap.add_argument("--set", dest="sets", action="append", required=True,
                    help="A's out,A's misses,B's out,B's misses (repeatable)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    sets = []
    for s in args.sets:
        paths = [Path(p) for p in s.split(",")]
        if len(paths) != 4:
            ap.error(f"--set {s}: four comma-separated files, A's out and misses, then B's")
        sets.append(paths)
    res = paired(sets, args.env)
    print(f"| style | states | {res['a']} | {res['b']} | only A right | only B right | "
          "exact McNemar p |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for v, c in res["styles"].items():
        print(f"| {v.removeprefix('adapter-')} | {c['states']} | {c['a']} ({c['a_agreement']:.3f}) "
              f"| {c['b']} ({c['b_agreement']:.3f}) | {c['only_a']} | {c['only_b']} "
              f"| {c['mcnemar_exact_p']} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
