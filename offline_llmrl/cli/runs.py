"""The scene, decision and run commands: ``describe``, ``ask``, ``probe``, ``train``, ``evaluate``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from offline_llmrl.cli.app import app
from offline_llmrl.cli.options import (
    AdapterOpt,
    BaseUrlOpt,
    CliError,
    ConfigOpt,
    DeviceOpt,
    EnvOpt,
    GpuLayersOpt,
    JsonOpt,
    ModelOpt,
    NBatchOpt,
    NCtxOpt,
    NoCacheOpt,
    OnErrorOpt,
    PromptOpt,
    ReasonOpt,
    SceneOpt,
    ThreadsOpt,
    backend_options,
    check_mode,
    non_negative,
    positive,
    read_yaml,
    scene_at,
)
from offline_llmrl.config import default_prompt, llm_options


@app.command()
def describe(
    env: str = EnvOpt,
    seed: int = typer.Option(0, help="reset seed"),
    steps: int = typer.Option(0, help="IDLE steps before the snapshot"),
    config: Path = ConfigOpt,
    as_json: bool = typer.Option(False, "--json", help="the structured scene as JSON"),
    prompt: str = typer.Option(None, help="the whole prompt of this variant (name or folder)"),
    mode: str = typer.Option("one", help="one | two answers (with --prompt)"),
    scene: str = SceneOpt,
):
    """The scene as the LLM sees it."""
    from offline_llmrl.prompts import PromptTemplate
    from offline_llmrl.prompts import describe as describe_text

    snap = scene_at(env, seed, steps, read_yaml(config))
    if as_json:
        typer.echo(json.dumps(snap.to_dict()))
    elif prompt is not None:
        req = PromptTemplate.load(prompt, scene).render(snap, None, check_mode(mode))
        for m in req.messages:
            typer.echo(f"### {m['role']}\n{m['content']}\n")
    else:
        typer.echo(describe_text(snap))


@app.command()
def ask(
    backend: str = typer.Option("rules", help="rules | lookahead | llama | openai | transformers"),
    env: str = EnvOpt,
    seed: int = 0,
    steps: int = 0,
    config: Path = ConfigOpt,
    prompt: str = PromptOpt,
    mode: str = typer.Option("one", help="one | two answers"),
    model: Path = ModelOpt,
    adapter: str = AdapterOpt,
    base_url: str = BaseUrlOpt,
    threads: int = ThreadsOpt,
    n_ctx: int = NCtxOpt,
    no_cache: bool = NoCacheOpt,
    on_llm_error: str = OnErrorOpt,
    scene: str = SceneOpt,
    n_batch: int = NBatchOpt,
    reasoning_tokens: int = ReasonOpt,
    gpu_layers: int = GpuLayersOpt,
    device: str = DeviceOpt,
    as_json: bool = JsonOpt,
):
    """Ask a backend for its decision on one scene."""
    from offline_llmrl.backends import LLM_BACKENDS, backend_from_name
    from offline_llmrl.cache import CachedBackend, DecisionCache
    from offline_llmrl.paths import cache_path
    from offline_llmrl.prompts import PromptTemplate

    if backend == "none":
        raise CliError("`ask` needs a backend that decides; choose one of rules, llama, openai")
    template = PromptTemplate.load(default_prompt(prompt, backend, model, adapter), scene)
    snap = scene_at(env, seed, steps, read_yaml(config))
    b = backend_from_name(backend, style=template.style, **llm_options(
        backend, template.name, backend_options(model, threads, n_ctx, adapter, base_url,
                                                on_llm_error, n_batch, reasoning_tokens,
                                                gpu_layers=gpu_layers, device=device)))
    if not no_cache and backend in LLM_BACKENDS:
        b = CachedBackend(b, DecisionCache(cache_path()))
    d = b.decide(template.render(snap, None, check_mode(mode)))
    if as_json:
        typer.echo(json.dumps({"backend": backend, "model": b.model_id, **d.to_dict()}))
    else:
        typer.echo(d.best if d.second is None else f"{d.best} {d.second}")


@app.command()
def train(
    backend: str = typer.Option(None, help="none | rules | lookahead | llama | openai | transformers "
                                "(default: rules)"),
    reward: str = typer.Option(None, help="env | absolute | next-best | combined | env-llm | proxy "
                               "(default: combined)"),
    objective: str = typer.Option(None, help="proxy reward: prompts/proxy/<objective> "
                                  "(default: conservative)"),
    proxy_weight: float = typer.Option(None, help="proxy reward: weight of the episode verdict (1)"),
    env_weight: float = typer.Option(None, help="proxy reward: weight of the env reward per step (0)"),
    proxy_credit: str = typer.Option(None, "--proxy-credit",
                                     help="proxy reward: last (its last step only, the "
                                     "paper's way; default) | spread (every step of the "
                                     "episode is paid the verdict, written back)"),
    algo: str = typer.Option(None, help="dqn | ppo (default: dqn)"),
    env: str = typer.Option(None, "--env", help="highway-env id (default: highway-fast-v0)"),
    sim: str = typer.Option(None, "--sim", help="what trains: highway-env | envpool (EnvPool's "
                            "C++ port, about 100x faster a step; default: envpool for "
                            "highway-fast-v0 and highway-v0 where EnvPool is installed, else "
                            "highway-env)"),
    eval_sim: str = typer.Option(None, "--eval-sim", help="what evaluates: highway-env (the "
                                 "reference; default) | envpool"),
    timesteps: int = typer.Option(None, help="environment steps (default: 20000)"),
    seed: int = typer.Option(None, help="seed (default: 0)"),
    n_envs: int = typer.Option(None, "--n-envs", help="envs stepped together, their LLM requests "
                               "in flight together (default: 1)"),
    out: Path = typer.Option(None, help="run folder (default "
                             "runs/<env>__<algo>__<reward>__<backend>__<seed>)"),
    config: Path = ConfigOpt,
    prompt: str = PromptOpt,
    model: Path = ModelOpt,
    adapter: str = AdapterOpt,
    base_url: str = BaseUrlOpt,
    threads: int = ThreadsOpt,
    n_ctx: int = NCtxOpt,
    weight_a: float = typer.Option(None, "--a", help="combined reward: speed weight "
                                                     "(default: configs/rewards.yml, 1)"),
    weight_b: float = typer.Option(None, "--b", help="combined reward: collision weight "
                                                     "(default: configs/rewards.yml, 1)"),
    weight_c: float = typer.Option(None, "--c", help="combined reward: LLM weight "
                                                     "(default: configs/rewards.yml, 3; the "
                                                     "paper's: 1); env-llm: the cost of a step "
                                                     "off the LLM's answer (0.5)"),
    hyperparams: Path = typer.Option(None, help="YAML of SB3 hyperparameter overrides"),
    no_cache: bool = NoCacheOpt,
    no_overlap: bool = typer.Option(False, "--no-overlap", help="no LLM call in a worker thread"),
    on_llm_error: str = OnErrorOpt,
    scene: str = SceneOpt,
    n_batch: int = NBatchOpt,
    reasoning_tokens: int = ReasonOpt,
    gpu_layers: int = GpuLayersOpt,
    device: str = DeviceOpt,
    llm_budget: float = typer.Option(None, "--llm-budget",
                                     help="share of steps that may call the model (0-1]; a "
                                     "reward student answers the rest (default: 0.05 for model "
                                     "backends; 1.0: every step, the paper's way)"),
    warmup_labels: int = typer.Option(None, "--warmup-labels",
                                      help="states from rollouts the model labels before "
                                      "training, to fit the reward student (default: 400 where "
                                      "no student is shipped for the model and prompt, else 0)"),
    reward_student: str = typer.Option(None, "--reward-student", metavar="shipped|fresh|RUN",
                                       help="where the reward student starts: shipped (default: "
                                       "the one pre-fit for the model and prompt; where there is "
                                       "none, a warm-up of the model's labels), fresh (untrained: "
                                       "steps wait for the model until it is shown faithful) or a "
                                       "run folder"),
    stand_in: str = typer.Option(None, "--stand-in",
                                 help="what pays a step the model has not answered: none "
                                 "(default: nothing, the step waits for the model) | rules | "
                                 "lookahead | twin (the prompt's deterministic driver); recorded "
                                 "in the run's summary"),
    llm_pace: str = typer.Option(None, "--llm-pace",
                                 help="faithful (default: steps wait for the model until the "
                                 "reward student is shown faithful, and again when its audits "
                                 "fall) | budget (never wait: the model is asked within "
                                 "--llm-budget only)"),
    llm_parallel: int = typer.Option(None, "--llm-parallel",
                                     help="model requests in flight at once, for a server "
                                     "that answers several (llama.cpp --parallel N, vLLM; "
                                     "default: 1)"),
    cold_start: str = typer.Option(None, "--cold-start", hidden=True,
                                   help="deprecated: --stand-in twin (rules) or none"),
    checkpoint_every: int = typer.Option(None, help="steps between checkpoints (0: none; "
                                         "default: 5000)"),
    save_replay_buffer: bool = typer.Option(None, "--save-replay-buffer/--no-save-replay-buffer",
                                            help="DQN: save the replay buffer with the model and "
                                            "each checkpoint, for resume (default: on)"),
    resume: Path = typer.Option(None, help="continue this run folder for --timesteps more "
                                "(from its newest checkpoint if it was killed)"),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
):
    """Train an agent; the run folder holds the model, config, logs and checkpoints."""
    from offline_llmrl.config import TrainConfig

    positive(timesteps, "--timesteps")
    if llm_parallel is not None and llm_parallel < 1:
        raise CliError(f"--llm-parallel must be a number of requests >= 1, got {llm_parallel}")
    if warmup_labels is not None and warmup_labels < 0:
        raise CliError(f"--warmup-labels must be >= 0, got {warmup_labels}")
    if cold_start is not None:
        from offline_llmrl.rewards.settings import LEGACY_COLD

        if cold_start not in LEGACY_COLD:
            raise CliError(f"unknown --cold-start {cold_start!r} (deprecated): use --stand-in "
                           "none | rules | lookahead | twin")
        if stand_in is None:
            stand_in = LEGACY_COLD[cold_start]
            llm_pace = llm_pace or "budget"
        typer.echo(f"--cold-start is deprecated and goes in the next release: use --stand-in "
                   f"{LEGACY_COLD[cold_start]} --llm-pace budget", err=True)
    if resume is not None:
        from offline_llmrl.runs import RunFolder

        folder = RunFolder(resume)
        if not folder.is_run(allow_checkpoint=True):
            folder.require()  # says what a run folder needs
        cfg = folder.load_config()
        cfg.timesteps = timesteps or TrainConfig.timesteps
        cfg.progress_bar = progress
        out_dir = resume
    else:
        defaults = TrainConfig()
        weights = {k: v for k, v in (("a", weight_a), ("b", weight_b), ("c", weight_c))
                   if v is not None}
        proxy = {k: v for k, v in (("env", env_weight), ("proxy", proxy_weight)) if v is not None}
        name = backend or defaults.llm.backend
        given = {
            "env_id": env, "algo": algo, "timesteps": timesteps, "seed": seed, "n_envs": n_envs,
            "sim": sim, "eval_sim": eval_sim,
            "env_config": read_yaml(config), "hyperparams": read_yaml(hyperparams, "SB3 settings"),
            "checkpoint_every": checkpoint_every, "progress_bar": progress,
            "save_replay_buffer": save_replay_buffer,
            "reward": {k: v for k, v in (("name", reward), ("objective", objective),
                                         ("weights", weights), ("proxy_weights", proxy),
                                         ("credit", proxy_credit)) if v},
            "llm": {"backend": name, "prompt": default_prompt(prompt, name, model, adapter),
                    "scene": scene, "cache": not no_cache, "overlap": not no_overlap,
                    "budget": llm_budget, "warmup_labels": warmup_labels,
                    "student": reward_student,
                    "stand_in": stand_in, "pace": llm_pace, "parallel": llm_parallel,
                    "options": backend_options(model, threads, n_ctx, adapter, base_url,
                                               on_llm_error, n_batch, reasoning_tokens,
                                               gpu_layers=gpu_layers, device=device)},
        }
        given["llm"] = {k: v for k, v in given["llm"].items() if v is not None}
        cfg = TrainConfig.from_dict({k: v for k, v in given.items() if v is not None})
        out_dir = out or Path("runs") / (f"{cfg.env_id}__{cfg.algo}__{cfg.reward.name}__"
                                         f"{cfg.llm.backend}__{cfg.seed}")
    # SB3 and torch load only once the settings are known good: a bad one is refused in about
    # two seconds, not five (train validates again; the second costs one env construction)
    cfg.validate()
    from offline_llmrl.training import train as run_train

    summary = run_train(cfg, out_dir, resume=resume is not None, argv=sys.argv,
                        log_line=lambda m: typer.echo(m, err=True))
    from offline_llmrl.training import provenance_lines

    typer.echo(json.dumps(summary, indent=2))
    for line in provenance_lines(summary):
        typer.echo(line, err=line.startswith("warning:"))
    typer.echo(f"run folder: {out_dir}")
    if summary["interrupted"]:
        typer.echo(f"interrupted; the model is saved: --resume {out_dir} continues", err=True)
        raise typer.Exit(130)


@app.command()
def evaluate(
    run: Path = typer.Argument(..., help="a run folder made by `train` or `experiment`"),
    episodes: int = typer.Option(None, help="evaluation episodes (default: 50, as the grids)"),
    seed: int = typer.Option(None, help="seed of the first episode (default: 10000, the held-out "
                             "evaluation seeds of the grids)"),
    check: bool = typer.Option(False, "--check", help="evaluate as the folder's eval.json says "
                               "(its episodes and seed) and exit 1 unless every figure matches"),
    as_json: bool = JsonOpt,
):
    """Evaluate a trained agent on the unshaped env with fixed, held-out seeds."""
    from offline_llmrl.evaluation import EVAL_EPISODES, EVAL_SEED, compare_evaluations
    from offline_llmrl.evaluation import evaluate_run as run_eval
    from offline_llmrl.runs import RunFolder

    saved = None
    if check:
        saved = RunFolder(run).require().evaluation()
        if saved is None or "episodes" not in saved:
            raise CliError(f"--check: {run} has no eval.json to check against")
    if episodes is None:
        episodes = int(saved["episodes"]) if saved else EVAL_EPISODES
    if seed is None:
        seed = int(saved.get("eval_seed", 100)) if saved else EVAL_SEED
    positive(episodes, "--episodes")
    non_negative(seed, "--seed")
    res = run_eval(run, episodes, seed)
    if as_json:
        typer.echo(json.dumps(res))
    else:
        for k, v in res.items():
            if k == "per_episode":
                typer.echo(f"{k:26s} {len(v)} records (--json prints them)")
            else:
                typer.echo(f"{k:26s} {v:.4f}" if isinstance(v, float) else f"{k:26s} {v}")
    if saved is not None:
        diff = compare_evaluations(saved, res)
        if diff:
            typer.echo(f"differs from {run / 'eval.json'}: {'; '.join(diff[:5])}", err=True)
            raise typer.Exit(1)
        typer.echo(f"matches {run / 'eval.json'} ({episodes} episodes from seed {seed})",
                   err=as_json)


@app.command()
def probe(
    backend: str = typer.Option("llama", help="rules | lookahead | llama | openai | transformers"),
    model: Path = ModelOpt,
    adapter: str = AdapterOpt,
    base_url: str = BaseUrlOpt,
    prompt: str = PromptOpt,
    states: int = typer.Option(200, help="number of varied states"),
    seed: int = 0,
    env: str = typer.Option("highway-fast-v0", help="the env the states come from (any "
                                                    "discrete-action highway-env env)"),
    teacher: str = typer.Option("rules", help="what the answers are compared with, in the "
                                              "prompt's style: rules | lookahead (the teacher "
                                              "of the adapter-lookahead-* prompts)"),
    threads: int = ThreadsOpt,
    scene: str = SceneOpt,
    gpu_layers: int = GpuLayersOpt,
    device: str = DeviceOpt,
    as_json: bool = JsonOpt,
):
    """How good are a backend's decisions? Agreement with the rules backend (or the look-ahead)
    on varied states."""
    from offline_llmrl.backends import RULE_BACKENDS, backend_class, backend_from_name
    from offline_llmrl.env import env_ids, make_raw_env
    from offline_llmrl.probe import probe as run_probe
    from offline_llmrl.probe import sample_states
    from offline_llmrl.prompts import PromptTemplate

    positive(states, "--states")
    non_negative(seed, "--seed")
    if env not in env_ids():
        make_raw_env(env).close()  # refused there in one line that says why
    if teacher not in RULE_BACKENDS:
        raise typer.BadParameter(f"choose one of {', '.join(RULE_BACKENDS)}",
                                 param_hint="--teacher")
    template = PromptTemplate.load(default_prompt(prompt, backend, model, adapter), scene)
    b = backend_from_name(backend, style=template.style, **llm_options(
        backend, template.name, backend_options(model, threads, None, adapter, base_url,
                                                gpu_layers=gpu_layers, device=device)))
    res = run_probe(b, sample_states(states, seed, env_id=env), template,
                    teacher=backend_class(teacher)(style=template.style))
    res = {"env_id": env, **res}
    if as_json:
        typer.echo(json.dumps(res))
    else:
        for k, v in res.items():
            typer.echo(f"{k:22s} {v}")
