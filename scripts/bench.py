"""Side-by-side speed figures of the llama backend against its baselines, in one process.

    python scripts/bench.py --json

Same scenes and seeds for every variant. Latency: the paper's way (whole prompt every call, no KV
reuse, free generation then a regex parse) against ours (fixed prefix kept in the KV cache,
pre-filled JSON, grammar-constrained action; decision cache off). Throughput: DQN training on
highway-fast-v0 with the env reward, the rules backend and the llama backend (cache on); and
the amortized reward (reward student, 5 % LLM budget, cold cache) against the env reward.
Decision latency of the two rule backends (rules, lookahead) on the same scenes:
``--rule-backends-only`` gives just those, in seconds and without a model.

``--sims``: the simulators side by side, each a whole ``train`` run (the run folder, the
wrappers, the reward student, the decision cache cold) of ``--sim-steps`` steps on
highway-env and on EnvPool, same seed: a DQN on the env reward, on the look-ahead-shaped
combined reward and on the bundled model's amortized combined reward (the default prompt
and its shipped reward student, as the main job runs it); the ratio of the wall
times, and for the model the share of the wall time it spent deciding and of the steps it
answered.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.backends.llama import LlamaBackend  # noqa: E402
from offline_llmrl.build import build_backend, build_env  # noqa: E402
from offline_llmrl.cache import CachedBackend, DecisionCache  # noqa: E402
from offline_llmrl.config import TrainConfig  # noqa: E402
from offline_llmrl.decision import ParseError, parse_answer  # noqa: E402
from offline_llmrl.models import DEFAULT_PROMPT  # noqa: E402
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.training import hyperparams  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def naive_latency(backend: LlamaBackend, requests, max_tokens: int) -> tuple[list[float], float]:
    """The paper's way: every call evaluates the whole prompt and generates free text."""
    llm = backend.llm
    lat, valid = [], 0
    for req in requests:
        t0 = time.perf_counter()
        llm.reset()  # no KV reuse
        out = llm.create_chat_completion(req.messages, max_tokens=max_tokens, temperature=0.0)
        text = out["choices"][0]["message"]["content"]
        try:
            best, _ = parse_answer(text)
            valid += best in req.allowed
        except ParseError:
            pass
        lat.append(time.perf_counter() - t0)
    return lat, valid / len(requests)


def ours_latency(backend: LlamaBackend, requests) -> tuple[list[float], float, float]:
    before = dict(backend.stats)
    lat, valid = [], 0
    backend.decide(requests[0])  # the fixed prefix enters the KV cache once, as in training
    for req in requests:
        t0 = time.perf_counter()
        d = backend.decide(req)
        lat.append(time.perf_counter() - t0)
        valid += d.best in req.allowed
    calls = backend.stats["calls"] - before["calls"]
    prefill = (backend.stats["prefill_tokens"] - before["prefill_tokens"]) / calls
    return lat, valid / len(requests), prefill


def train_throughput(cfg: TrainConfig, backend, torch_threads: int = 1) -> tuple[float, dict]:
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(torch_threads)
    env = build_env(cfg, backend)
    hp = hyperparams("dqn", cfg.env_id, {"learning_starts": 50})
    model = DQN(env=env, seed=cfg.seed, verbose=0, **hp)
    t0 = time.perf_counter()
    model.learn(cfg.timesteps, progress_bar=False)
    wall = time.perf_counter() - t0
    timing = dict(env.timing)
    env.close()
    shares = {k: round(v / wall, 4) for k, v in timing.items() if k.endswith("_s")}
    return cfg.timesteps / wall, shares


def amortized_throughput(steps: int, seed: int, threads: int) -> dict:
    """DQN on the env reward against DQN on the amortized llama reward, same steps and seeds.

    The amortized run starts from a cold decision cache (an empty file) and includes everything
    a real run does: building the backend and the student, the worker, deferred labels.
    """
    import torch
    from stable_baselines3 import DQN

    from offline_llmrl.build import build_labeller
    from offline_llmrl.training import DeferredLabels

    torch.set_num_threads(1)
    base = {"env_id": "highway-fast-v0", "algo": "dqn", "timesteps": steps, "seed": seed,
            "progress_bar": False, "checkpoint_every": 0}
    env_cfg = TrainConfig.from_dict({**base, "reward": {"name": "env"}, "llm": {"backend": "none"}})
    t0 = time.perf_counter()
    env = build_env(env_cfg)
    DQN(env=env, seed=seed, verbose=0, **hyperparams("dqn", base["env_id"])).learn(steps)
    env_wall = time.perf_counter() - t0
    env.close()

    os.environ["OFFLINE_LLMRL_CACHE"] = str(Path(tempfile.mkdtemp()) / "cold-cache.sqlite")
    cfg = TrainConfig.from_dict({**base, "reward": {"name": "combined"},
                                 "llm": {"backend": "llama", "prompt": "adapter-default",
                                         "options": {"n_threads": threads}}})
    t0 = time.perf_counter()
    backend = build_backend(cfg)
    labeller = build_labeller(cfg, backend)
    env = build_env(cfg, backend, labeller)
    deferred = DeferredLabels([env])
    DQN(env=env, seed=seed, verbose=0, **hyperparams("dqn", base["env_id"])).learn(
        steps, callback=deferred)
    env.close()  # waits for the answers still out
    wall = time.perf_counter() - t0
    st = labeller.summary()
    return {
        "amortized_steps": steps,
        "steps_per_s_env_dqn": round(steps / env_wall, 2),
        "steps_per_s_amortized": round(steps / wall, 2),
        "amortized_vs_env_throughput": round(env_wall / wall, 3),
        "amortized_llm_share": st["llm_share"],
        "amortized_llm_calls": st["llm_calls"],
        "amortized_audits": st["audits"],
        "amortized_audit_agreement": (round(st["audit_agreement"], 4)
                                      if st["audit_agreement"] is not None else None),
        "amortized_sources": {k: st[f"from_{k}"] for k in ("llm", "cache", "student")},
        "amortized_deferred_labels": deferred.applied,
    }


def rule_backend_latency(n: int, seed: int) -> dict:
    """Per-decision latency [ms] of the rules and look-ahead backends on ``n`` varied states,
    each style, the same requests for both (a warm-up pass first)."""
    from offline_llmrl.backends.lookahead import LookaheadBackend
    from offline_llmrl.backends.rules import RulesBackend

    template = PromptTemplate.load("paper")
    requests = [template.render(s, "IDLE", "two") for s in sample_states(n, seed)]
    out: dict = {"rule_backend_states": n}
    for style in ("default", "conservative", "aggressive"):
        for cls in (RulesBackend, LookaheadBackend):
            backend = cls(style)
            for r in requests:
                backend.decide(r)
            times = []
            for r in requests:
                t0 = time.perf_counter()
                backend.decide(r)
                times.append(time.perf_counter() - t0)
            key = f"{backend.name}_{style}"
            out[f"{key}_latency_p50_ms"] = round(1000 * statistics.median(times), 4)
            out[f"{key}_latency_p95_ms"] = round(1000 * pct(times, 0.95), 4)
        out[f"lookahead_vs_rules_latency_{style}"] = round(
            out[f"lookahead_{style}_latency_p50_ms"] / out[f"rules_{style}_latency_p50_ms"], 2)
    return out


def sim_throughput(steps: int, seed: int, threads: int) -> dict:
    """Wall time of the same ``train`` run on highway-env and on EnvPool, per reward."""
    from offline_llmrl.training import train

    spent = {"s": 0.0}
    decide = LlamaBackend.decide

    def timed(self, request):  # the model's own time, whichever thread asks
        t0 = time.perf_counter()
        try:
            return decide(self, request)
        finally:
            spent["s"] += time.perf_counter() - t0

    LlamaBackend.decide = timed
    variants = {
        "env": ({"name": "env"}, {"backend": "none"}),
        "lookahead": ({"name": "combined"}, {"backend": "lookahead"}),
        "llama_amortized": ({"name": "combined"}, {"backend": "llama", "prompt": DEFAULT_PROMPT,
                                                   "options": {"n_threads": threads}}),
    }
    out: dict = {"sim_steps": steps, "threads": threads, "llama_prompt": DEFAULT_PROMPT}
    for name, (reward, llm) in variants.items():
        walls = {}
        for sim in ("highway-env", "envpool"):
            folder = Path(tempfile.mkdtemp()) / "run"
            os.environ["OFFLINE_LLMRL_CACHE"] = str(folder.parent / "cold-cache.sqlite")
            cfg = TrainConfig.from_dict({
                "algo": "dqn", "timesteps": steps, "seed": seed, "sim": sim,
                "checkpoint_every": 0, "progress_bar": False, "save_replay_buffer": False,
                "reward": reward, "llm": llm})
            spent["s"] = 0.0
            t0 = time.perf_counter()
            summary = train(cfg, folder)
            walls[sim] = time.perf_counter() - t0
            out[f"{name}_{sim}_wall_s"] = round(walls[sim], 1)
            if "reward_student" in summary:
                st = summary["reward_student"]
                out[f"{name}_{sim}_model_wall_share"] = round(spent["s"] / walls[sim], 3)
                out[f"{name}_{sim}_model_step_share"] = st["llm_share"]
                out[f"{name}_{sim}_budget"] = st["budget"]
                out[f"{name}_{sim}_student_started_from"] = st.get("started_from")
        out[f"{name}_envpool_speedup"] = round(walls["highway-env"] / walls["envpool"], 2)
    LlamaBackend.decide = decide
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--states", type=int, default=16, help="scenes for the latency figures")
    ap.add_argument("--naive-max-tokens", type=int, default=96)
    ap.add_argument("--train-steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--model", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency-only", action="store_true", help="skip the training throughput")
    ap.add_argument("--amortized-steps", type=int, default=2000,
                    help="steps of the amortized-reward DQN and its env-reward twin (0: skip)")
    ap.add_argument("--amortized-only", action="store_true",
                    help="only the amortized-reward figures")
    ap.add_argument("--rule-backends-only", action="store_true",
                    help="only the rules and look-ahead decision latency")
    ap.add_argument("--rule-states", type=int, default=400,
                    help="states for the rule backends' latency")
    ap.add_argument("--sims", action="store_true",
                    help="only the simulators side by side (highway-env against EnvPool)")
    ap.add_argument("--sim-steps", type=int, default=20000,
                    help="training steps of each --sims run (default: 20000)")
    args = ap.parse_args()
    if args.sims:
        res = sim_throughput(args.sim_steps, args.seed, args.threads)
        res["machine"] = f"{platform.machine()} {os.cpu_count()} cores, {platform.processor() or '?'}"
        print(json.dumps(res, indent=2))
        return
    if args.rule_backends_only:
        res = rule_backend_latency(args.rule_states, args.seed)
        res["machine"] = f"{platform.machine()} {os.cpu_count()} cores"
        print(json.dumps(res, indent=2))
        return
    if args.amortized_only:
        res = amortized_throughput(args.amortized_steps, args.seed, args.threads)
        res["machine"] = f"{platform.machine()} {os.cpu_count()} cores"
        print(json.dumps(res, indent=2))
        return

    scenes = sample_states(args.states, args.seed)
    backend = LlamaBackend(model=args.model, n_threads=args.threads, adapter="none")
    paper = PromptTemplate.load("paper")
    compact = PromptTemplate.load("compact")
    req_paper = [paper.render(s, "IDLE") for s in scenes]
    req_compact = [compact.render(s, "IDLE") for s in scenes]

    naive, naive_valid = naive_latency(backend, req_paper, args.naive_max_tokens)
    ours, ours_valid, prefill = ours_latency(backend, req_paper)
    ours_c, ours_c_valid, prefill_c = ours_latency(backend, req_compact)

    # the shipped configuration: bundled base + adapter, on the prompt the adapter learned;
    # merged into the base when `models fetch` built the merged file, else applied at load
    student = PromptTemplate.load("adapter-default")
    req_student = [student.render(s, "IDLE") for s in scenes]
    base_s, _, prefill_s = ours_latency(backend, req_student)
    tuned = LlamaBackend(model=args.model, n_threads=args.threads)
    tuned_s, tuned_valid, _ = ours_latency(tuned, req_student)
    runtime_s = None
    if tuned.merged_path is not None:
        at_load = LlamaBackend(model=args.model, n_threads=args.threads, merged=False)
        runtime_s, _, _ = ours_latency(at_load, req_student)
        del at_load

    train: dict = {}
    if not args.latency_only:
        base = dict(env_id="highway-fast-v0", algo="dqn", timesteps=args.train_steps,
                    seed=args.seed, progress_bar=False, checkpoint_every=0)

        def config(**kw: str) -> TrainConfig:
            return TrainConfig.from_dict({**base, **kw})

        sps_env, _ = train_throughput(config(backend="none", reward="env"), None)
        sps_env_t2, _ = train_throughput(config(backend="none", reward="env"), None, 2)
        from offline_llmrl.backends.rules import RulesBackend

        sps_rules, _ = train_throughput(config(backend="rules", reward="combined"), RulesBackend())
        from offline_llmrl.backends.lookahead import LookaheadBackend

        sps_look, _ = train_throughput(config(backend="lookahead", reward="combined"),
                                       LookaheadBackend())
        cache = DecisionCache(Path(tempfile.mkdtemp()) / "bench-cache.sqlite")
        cached = CachedBackend(tuned, cache)
        sps_llama, shares = train_throughput(
            config(backend="llama", reward="combined", prompt="adapter-default"), cached)
        train = {
            "train_steps": args.train_steps,
            "steps_per_s_env": round(sps_env, 2),
            "steps_per_s_env_torch_2_threads": round(sps_env_t2, 2),
            "steps_per_s_rules": round(sps_rules, 2),
            "steps_per_s_llama": round(sps_llama, 2),
            "steps_per_s_lookahead": round(sps_look, 2),
            "rules_vs_env_throughput": round(sps_rules / sps_env, 3),
            "lookahead_vs_env_throughput": round(sps_look / sps_env, 3),
            "llama_vs_env_throughput": round(sps_llama / sps_env, 3),
            "cache_hit_rate": round(cache.hit_rate, 4),
            "llama_step_time_share": shares,
        }

    res = {
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.processor() or '?'}",
        "model": backend.model_id,
        "threads": args.threads,
        "states": args.states,
        "naive_latency_p50_s": round(statistics.median(naive), 4),
        "naive_valid_rate": naive_valid,
        "latency_p50_s": round(statistics.median(ours), 4),
        "latency_p95_s": round(pct(ours, 0.95), 4),
        "latency_ratio": round(statistics.median(naive) / statistics.median(ours), 2),
        "prefill_tokens_per_decision": round(prefill, 1),
        "compact_latency_p50_s": round(statistics.median(ours_c), 4),
        "compact_latency_p95_s": round(pct(ours_c, 0.95), 4),
        "compact_latency_ratio": round(statistics.median(naive) / statistics.median(ours_c), 2),
        "compact_prefill_tokens_per_decision": round(prefill_c, 1),
        "student_latency_p50_s": round(statistics.median(base_s), 4),
        "student_prefill_tokens_per_decision": round(prefill_s, 1),
        "adapter_latency_p50_s": round(statistics.median(tuned_s), 4),
        "adapter_vs_base_latency": round(statistics.median(tuned_s) / statistics.median(base_s), 3),
        "adapter_model": tuned.model_id,
        "adapter_merged": tuned.merged_path is not None,
        "valid_rate": min(ours_valid, ours_c_valid, tuned_valid),
    }
    if runtime_s is not None:
        res["adapter_at_load_latency_p50_s"] = round(statistics.median(runtime_s), 4)
        res["adapter_at_load_vs_base_latency"] = round(
            statistics.median(runtime_s) / statistics.median(base_s), 3)
    res.update(rule_backend_latency(args.rule_states, args.seed))
    res.update(train)
    if args.amortized_steps > 0 and not args.latency_only:
        res.update(amortized_throughput(args.amortized_steps, args.seed, args.threads))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:36s} {v}")


if __name__ == "__main__":
    main()
