"""A served model slower than the machine steps: who pays the reward, how long the run takes, and
what its agent learns, against the same server answering at once.

    python scripts/bench_pace.py --timesteps 20000 --delay-s 1.5 --parallel 1,4 --seeds 0 \
        --out results/bench/pace --json

Each run trains the default DQN against ``scripts/eager_server.py`` (an OpenAI-compatible
loopback server that accelerates wherever it may, unlike the rules driver and the look-ahead)
with the default settings (the faithful pace, no stand-in, a warm-up of ``DEFAULT_WARMUP``
labels, since no student is shipped for this model), once per ``--parallel`` value with the
server answering after ``--delay-s``, and once with it answering at once. Side by side in one
process: the wall time of each run (and the ratio of the parallel ones to the first), the
share of steps each source paid, and the trained agent's behaviour on 50 held-out episodes
(mean speed, lane changes, collisions). Every run uses its own empty decision cache, so no run
starts warm from another's answers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from eager_server import EagerServer  # noqa: E402

from offline_llmrl.config import TrainConfig  # noqa: E402
from offline_llmrl.evaluation import evaluate_run  # noqa: E402
from offline_llmrl.training import train  # noqa: E402


def one_run(out: Path, delay_s: float, parallel: int, timesteps: int, seed: int,
            episodes: int) -> dict:
    run = out / f"delay{delay_s:g}-parallel{parallel}-seed{seed}"
    if (run / "bench.json").is_file():  # resume: a finished run is read, not run again
        return json.loads((run / "bench.json").read_text())
    os.environ["OFFLINE_LLMRL_CACHE"] = str(run.with_suffix(".sqlite"))
    run.with_suffix(".sqlite").unlink(missing_ok=True)
    server = EagerServer(delay_s)
    try:
        cfg = TrainConfig.from_dict({
            "timesteps": timesteps, "seed": seed, "progress_bar": False, "checkpoint_every": 0,
            "save_replay_buffer": False, "reward": {"name": "combined"},
            "llm": {"backend": "openai", "prompt": "compact", "parallel": parallel,
                    "options": {"base_url": server.url, "model": "eager"}}})
        t0 = time.perf_counter()
        summary = train(cfg, run, argv=["bench_pace.py"])
        wall = time.perf_counter() - t0
    finally:
        server.close()
    ev = evaluate_run(run, episodes)
    st = summary["reward_student"]
    res = {"delay_s": delay_s, "parallel": parallel, "seed": seed, "timesteps": timesteps,
           "wall_s": round(wall, 1), "warmup_s": st.get("warmup_wall_s"),
           "warmup_labels": st.get("warmup_labels"),
           "warmup_agreement": st.get("warmup_held_out_agreement"),
           "server_requests": server.requests, "server_peak_in_flight": server.peak,
           "server_answers": server.answers, "paid_by": summary["paid_by"],
           "waited_steps": st["waited_steps"], "wait_s": st["wait_s"],
           "eval_mean_speed": round(ev["mean_speed"], 3),
           "eval_lane_changes": round(ev["lane_changes_per_episode"], 3),
           "eval_collision_rate": ev["collision_rate"],
           "eval_return": round(ev["mean_env_reward"], 3)}
    (run / "bench.json").write_text(json.dumps(res, indent=2))
    return res


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=20000)
    ap.add_argument("--delay-s", type=float, default=1.5)
    ap.add_argument("--parallel", default="1,4", help="requests in flight, comma-separated")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("results/reported/bench/pace"))
    ap.add_argument("--no-at-once", action="store_true", help="skip the at-once server's runs")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in a.seeds.split(",")]
    rows = []
    for seed in seeds:
        for parallel in (int(p) for p in a.parallel.split(",")):
            rows.append(one_run(a.out, a.delay_s, parallel, a.timesteps, seed, a.episodes))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        if not a.no_at_once:
            rows.append(one_run(a.out, 0.0, 1, a.timesteps, seed, a.episodes))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    first = {r["seed"]: r["wall_s"] for r in rows if r["delay_s"] > 0 and r["parallel"] ==
             int(a.parallel.split(",")[0])}
    for r in rows:
        if r["delay_s"] > 0 and r["seed"] in first:
            r["wall_ratio_to_first"] = round(r["wall_s"] / first[r["seed"]], 3)
    report = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "rows": rows}
    (a.out / "bench_pace.json").write_text(json.dumps(report, indent=2))
    if a.json:
        print(json.dumps(report, indent=2))
    else:
        for r in rows:
            print(f"delay {r['delay_s']:>4} s, {r['parallel']} in flight, seed {r['seed']}: "
                  f"{r['wall_s']:>7.1f} s ({r.get('wall_ratio_to_first', '-')}x), paid model "
                  f"{r['paid_by']['model']}, student {r['paid_by']['student']}, stand-in "
                  f"{r['paid_by']['stand_in']}; eval speed {r['eval_mean_speed']} m/s")


if __name__ == "__main__":
    main()
