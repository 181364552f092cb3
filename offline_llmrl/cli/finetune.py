"""The ``finetune`` command: a LoRA adapter for the bundled model, taught by any backend."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from offline_llmrl.cli.app import app


@app.command()
def finetune(
    task: str = typer.Option("decide", help="decide (the per-step driving decision) | judge "
                                            "(the episode verdict of the proxy reward)"),
    episodes: int = typer.Option(1500, help="judge: episodes to record (train plus held out)"),
    episodes_file: list[Path] = typer.Option(None, "--episodes-file",
                                             help="judge: learn from these saved judged episodes "
                                             "instead of recording (repeatable)"),
    save_episodes: Path = typer.Option(None, "--save-episodes",
                                       help="judge: write the judged episodes here (JSON)"),
    teacher: str = typer.Option("rules", help="teacher backend: rules (the style's rules, or the "
                                              "objective's rule.yml) | lookahead | llama | "
                                              "openai | transformers"),
    teacher_model: str = typer.Option(None, help="the teacher's GGUF file (llama), "
                                                 "checkpoint (transformers) or model name "
                                                 "(openai)"),
    teacher_base_url: str = typer.Option(None, help="OpenAI-compatible server of an openai "
                                                    "teacher (default: OPENAI_BASE_URL)"),
    teacher_prompt: str = typer.Option(None, help="what a model teacher reads: paper (the "
                                                  "style's paper-length prompt, default) or "
                                                  "adapter (the adapter's own compact prompt)"),
    styles: str = typer.Option("default,conservative,aggressive",
                               help="comma-separated rules styles; each trains adapter-<style>"),
    states: int = typer.Option(300, help="varied states to sample (train plus held out)"),
    envs: str = typer.Option(None, "--envs",
                             help="decide: sample the states from these envs, comma-separated "
                             "(e.g. highway-fast-v0,merge-v0,roundabout-v0), shared out evenly, "
                             "and report the held-out agreement per env (default: the straight "
                             "highway alone)"),
    out: Path = typer.Option(Path("models/adapters/highway-135m"),
                             help="adapter path; .gguf is added"),
    model: Path = typer.Option(None, help="base GGUF (default: the bundled model)"),
    seed: int = 0,
    holdout: float = typer.Option(0.2, help="share of states held out for the probe"),
    rank: int = typer.Option(8, help="LoRA rank"),
    alpha: float = typer.Option(16.0, help="LoRA alpha"),
    lr: float = typer.Option(1e-3, help="peak learning rate"),
    batch: int = typer.Option(8, help="sequences per step"),
    epochs: float = typer.Option(1.0),
    max_steps: int = typer.Option(None, help="stop after this many steps"),
    threads: int = typer.Option(
        None, help="CPU threads (default: OFFLINE_LLMRL_THREADS, else up to 2)"),
    verify: int = typer.Option(4, help="held-out states to compare llama.cpp with PEFT on"),
    eval_states: int = typer.Option(None, help="held-out states to probe (default: all)"),
    eval_base: bool = typer.Option(True, "--eval-base/--no-eval-base",
                                   help="decide: probe the base model on the same held-out states "
                                   "too, for comparison (it doubles the probe's time)"),
    cap: int = typer.Option(None, help="decide: at most this many training examples per style "
                                       "and target action (default: no cap)"),
    report: Path = typer.Option(None, help="write the report as JSON here"),
    hf_out: Path = typer.Option(None, help="also write the base with the adapter folded in "
                                           "as a Hugging Face folder (transformers backend)"),
    work_dir: Path = typer.Option(None, "--work-dir",
                                  help="decide: keep the states, the labelled examples and a LoRA "
                                  "checkpoint here; the same command again goes on from the last "
                                  "checkpoint (a folder of a run with other settings is refused)"),
    save_every: int = typer.Option(10, help="with --work-dir: save a checkpoint every this many "
                                            "steps"),
    init_adapter: str = typer.Option(None, "--init-adapter",
                                     help="decide: start the LoRA from this GGUF adapter (a file, "
                                     "or a shipped adapter's file name) instead of from scratch, "
                                     "at its rank and alpha"),
    as_json: bool = typer.Option(False, "--json"),
):
    """LoRA-tune the local model on a teacher's answers; export a llama.cpp adapter."""
    from offline_llmrl.finetune.data import TEACHERS, FinetuneError
    from offline_llmrl.finetune.lora import TrainSettings
    from offline_llmrl.finetune.pipeline import finetune as run
    from offline_llmrl.models import check_gguf, default_model_path
    from offline_llmrl.rewards.judges import JUDGES

    if task not in ("decide", "judge"):
        raise typer.BadParameter("choose decide or judge", param_hint="--task")
    allowed = TEACHERS if task == "decide" else JUDGES
    if teacher not in allowed:
        raise typer.BadParameter(f"choose one of {', '.join(allowed)}", param_hint="--teacher")
    if task == "judge" and episodes < 10:
        raise typer.BadParameter("need at least 10 episodes", param_hint="--episodes")
    options = {k: v for k, v in (("model", teacher_model), ("base_url", teacher_base_url))
               if v is not None}
    if cap is not None and cap < 1:
        raise typer.BadParameter("keep at least one example per target", param_hint="--cap")
    if states < 2:
        raise typer.BadParameter("need at least 2 states", param_hint="--states")
    if work_dir is not None and task != "decide":
        raise typer.BadParameter("only --task decide keeps a work folder", param_hint="--work-dir")
    if save_every < 1:
        raise typer.BadParameter("save at least every step", param_hint="--save-every")
    mix = [e.strip() for e in (envs or "").split(",") if e.strip()] or None
    if mix is not None:
        from offline_llmrl.env import env_ids

        if task != "decide":
            raise FinetuneError("--envs: only --task decide samples states; drop --envs")
        offered = env_ids()
        unknown = [e for e in mix if e not in offered]
        if unknown:
            raise FinetuneError(f"--envs: {unknown[0]} is not a discrete-action highway-env env; "
                                f"choose from {', '.join(offered)}")
        if len(mix) > states:
            raise FinetuneError(f"--envs: {len(mix)} envs need at least as many states; "
                                f"raise --states")
    base = model or default_model_path()
    check_gguf(base)
    start = None
    if init_adapter is not None:
        start = _init_adapter(init_adapter, task, rank, alpha)
    settings = TrainSettings(rank=rank, alpha=alpha, lr=lr, batch=batch, epochs=epochs,
                             max_steps=max_steps, seed=seed, threads=threads)
    from offline_llmrl.finetune.pipeline import finetune_judge

    if task == "judge" and out == Path("models/adapters/highway-135m"):
        out = Path("models/adapters/highway-135m-judge")
    # a FinetuneError reaches main(): one line, exit 2
    if task == "judge":
        res = finetune_judge(episodes, out, base, seed=seed, holdout=holdout,
                             settings=settings, report_path=report, log=typer.echo,
                             teacher=teacher, teacher_options=options,
                             data_out=save_episodes, episodes_files=episodes_file or None)
    else:
        res = run([s.strip() for s in styles.split(",") if s.strip()], states, out, base,
                  seed=seed, holdout=holdout, settings=settings, verify=verify,
                  eval_states=eval_states, report_path=report, log=typer.echo,
                  teacher=teacher, teacher_prompt=teacher_prompt, teacher_options=options,
                  hf_out=hf_out, cap=cap, envs=mix, work=work_dir, save_every=save_every,
                  eval_base=eval_base, init_adapter=start)
    if as_json:
        typer.echo(json.dumps(res))
        return
    typer.echo(f"adapter {res['adapter']} ({res['adapter_bytes'] / 1e6:.1f} MB)")
    if task == "judge":
        for o, r in res.get("eval", {}).items():
            typer.echo(f"{o:14s} agreement {r['agreement']:.3f} (base "
                       f"{res['eval_base'][o]['agreement']:.3f}), Yes {r['judge_yes_share']:.2f} "
                       f"(teacher {r['teacher_yes_share']:.2f}), {r['latency_mean_s']:.2f} s")
        return
    for v, r in res.get("eval", {}).get("styles", {}).items():
        base_r = res.get("eval_base", {}).get("styles", {}).get(v)
        typer.echo(f"{v:22s} agreement {r['agreement']:.3f}"
                   + (f" (base {base_r['agreement']:.3f})" if base_r else ""))
    for e, r in res.get("eval_by_env", {}).items():
        typer.echo(f"{e:22s} " + ", ".join(f"{v} {s['agreement']:.3f}"
                                           for v, s in r["styles"].items()))
    if "style_split" in res.get("eval", {}):
        typer.echo(f"style split            {res['eval']['style_split']}")


def _init_adapter(name: str, task: str, rank: int, alpha: float) -> Path:
    """``--init-adapter``, checked before anything is sampled or written: a LoRA GGUF (a path,
    or a shipped adapter's file name) of the rank and alpha this run trains."""
    from offline_llmrl.finetune.data import FinetuneError
    from offline_llmrl.finetune.export import check_adapter
    from offline_llmrl.models import adapter_by_name

    if task != "decide":
        raise typer.BadParameter("only --task decide goes on from an adapter",
                                 param_hint="--init-adapter")
    path = adapter_by_name(name)
    if not path.is_file():
        raise FinetuneError(f"--init-adapter: {name} not found; pass a LoRA GGUF file or the "
                            f"file name of a shipped adapter (models/adapters/)")
    check_adapter(path, rank, alpha)
    return path
