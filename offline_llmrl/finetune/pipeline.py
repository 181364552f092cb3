"""The whole run: sample states, label them by a teacher, train the LoRA, export it, check it."""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from offline_llmrl.finetune.check import agreement, verify_export
from offline_llmrl.finetune.data import (
    Example,
    FinetuneError,
    build_examples,
    collect_mixed_states,
    collect_states,
    env_action_names,
    make_teachers,
    split_states,
    teacher_style,
    variant_for,
)
from offline_llmrl.finetune.export import export_adapter, export_hf, import_adapter
from offline_llmrl.finetune.lora import TrainSettings, load_hf, train_lora
from offline_llmrl.scene import Scene

WORK_FILE = "run.json"  # a work folder's settings, states and examples


def _train_and_export(examples: list[Any], model: Path, gguf_out: Path, settings: TrainSettings,
                      progress: bool, log: Any, work: Path | None = None,
                      save_every: int = 10,
                      init_adapter: Path | None = None) -> tuple[Any, Any, Any]:
    """LoRA on ``examples`` over the HF copy of ``model``, exported to ``gguf_out``; with
    ``work``, checkpointed there and resumed from there; with ``init_adapter``, the LoRA starts
    from that adapter's weights instead of PEFT's initialisation."""
    hf_model, tok = load_hf(model)

    def start(peft_model: Any) -> None:
        n = import_adapter(peft_model, Path(init_adapter), model, settings.rank, settings.alpha)
        log(f"LoRA starts from {Path(init_adapter).name} ({n} layers)")

    peft_model, result = train_lora(hf_model, tok, examples, settings, progress,
                                    checkpoint=work, save_every=save_every,
                                    start=start if init_adapter else None)
    if result.resumed_from:
        log(f"resumed at step {result.resumed_from} of {result.steps} from {work}")
    log(f"trained {result.steps} steps in {result.seconds:.0f} s "
        f"({result.seconds_per_step:.2f} s/step)")
    export_adapter(peft_model, model, gguf_out, settings.alpha)
    return peft_model, tok, result


def read_work(work: Path) -> tuple[dict[str, Any], list[tuple[str, Scene]],
                                   list[tuple[str, Scene]], list[Example]] | None:
    """What ``work`` holds: the run's settings (its key), its train and held-out states, each
    tagged with its env, and its labelled examples; None where it holds none yet."""
    path = Path(work) / WORK_FILE
    if not path.exists():
        return None
    data = json.loads(path.read_text())

    def scenes(rows: list[list[Any]]) -> list[tuple[str, Scene]]:
        return [(env, _scene(d, *rest)) for env, d, *rest in rows]

    return (data["key"], scenes(data["train"]), scenes(data["held"]),
            [Example(**ex) for ex in data["examples"]])


def load_work(work: Path, key: dict[str, Any]
              ) -> tuple[list[tuple[str, Scene]], list[tuple[str, Scene]], list[Example]] | None:
    """The states and examples a run with these settings saved in ``work``; None where it holds
    none yet. A folder of a run with other settings is refused, naming the first that differs."""
    saved = read_work(work)
    if saved is None:
        return None
    held_key, train, held, examples = saved
    want = json.loads(json.dumps(key))  # as the folder holds it: tuples read back as lists
    if held_key != want:
        name = next(k for k in want if held_key.get(k) != want[k])
        raise FinetuneError(f"{work}: it holds a fine-tune run with another {name} "
                            f"({held_key.get(name)!r}); pass another --work-dir or remove it")
    return train, held, examples


def _plain(value: Any) -> Any:
    """A numpy scalar that slipped into a scene as the Python number it holds: minutes of
    sampling are not lost to a type json cannot write."""
    item = getattr(value, "item", None)
    if item is None:
        raise TypeError(f"{type(value).__name__} is not JSON serializable")
    return item()


def _row(env_id: str, scene: Scene) -> list[Any]:
    """A state as the work folder keeps it: its JSON form, and beside it what the look-ahead
    reads that the JSON form leaves out (``Scene.extra``: the ego's target speeds, who is
    changing lane) and whether the ego had crashed."""
    return [env_id, scene.to_dict(), {"extra": scene.extra, "crashed": scene.crashed}]


def _scene(data: dict[str, Any], more: dict[str, Any] | None = None) -> Scene:
    scene = Scene.from_dict(data)
    if more is None:
        return scene
    extra = {k: tuple(v) if isinstance(v, list) else v for k, v in more["extra"].items()}
    return replace(scene, extra=extra, crashed=bool(more["crashed"]))


def save_work(work: Path, key: dict[str, Any], train: list[tuple[str, Scene]],
              held: list[tuple[str, Scene]], examples: list[Example]) -> None:
    Path(work).mkdir(parents=True, exist_ok=True)
    tmp = Path(work) / (WORK_FILE + ".tmp")
    tmp.write_text(json.dumps({
        "key": key, "train": [_row(e, s) for e, s in train],
        "held": [_row(e, s) for e, s in held], "examples": [asdict(ex) for ex in examples]},
        default=_plain))
    tmp.replace(Path(work) / WORK_FILE)


def finetune(styles: list[str], states: int, out: Path, model: Path, seed: int = 0,
             holdout: float = 0.1, settings: TrainSettings | None = None, verify: int = 4,
             eval_states: int | None = None, progress: bool = True, report_path: Path | None = None,
             log: Any = print, teacher: str = "rules", teacher_prompt: str | None = None,
             teacher_options: dict[str, Any] | None = None,
             hf_out: Path | None = None, cap: int | None = None,
             envs: list[str] | None = None, work: Path | None = None,
             save_every: int = 10, eval_base: bool = True,
             init_adapter: Path | None = None) -> dict[str, Any]:
    """Sample, render, label by ``teacher``, train, export to ``out`` (``.gguf`` added) and
    measure against the same teacher; returns a report. ``cap``: at most this many examples
    per style and target. ``envs``: states from a mix of these envs (``collect_mixed_states``),
    and the held-out agreement per env beside the whole (``eval_by_env``); None: the straight
    highway alone, as before. ``work``: a folder that keeps the states, the labelled examples
    and a LoRA checkpoint every ``save_every`` steps; the same call again goes on from there
    (a folder of a run with other settings is refused). ``eval_base``: probe the base model on
    the same held-out states too (``eval_base`` in the report), which doubles the probe.
    ``init_adapter``: a GGUF adapter of the same rank and alpha the LoRA starts from (an
    adapter taught again on a moved teacher, without a whole epoch from scratch)."""
    from offline_llmrl.backends.llama import LlamaBackend

    settings = settings or TrainSettings(seed=seed)
    variants = [variant_for(s) for s in styles]
    teachers = make_teachers(variants, teacher, teacher_prompt, teacher_options)
    out = Path(out)
    gguf_out = out if out.suffix == ".gguf" else out.with_name(out.name + ".gguf")
    key = {"styles": variants, "states": states, "envs": envs, "seed": seed, "holdout": holdout,
           "teacher": teacher, "teacher_prompt": teacher_prompt,
           "teacher_options": teacher_options or {}, "cap": cap,
           "model": {"name": Path(model).name, "bytes": Path(model).stat().st_size},
           **({"init_adapter": {"name": Path(init_adapter).name,
                                "bytes": Path(init_adapter).stat().st_size}}
              if init_adapter else {}),
           "settings": {k: v for k, v in asdict(settings).items() if k not in ("threads", "bf16")}}
    saved = load_work(work, key) if work else None
    t0 = time.perf_counter()
    if saved:
        train_tagged, held_tagged, examples = saved
        log(f"states and examples from {work / WORK_FILE}")
    else:
        tagged = (collect_mixed_states(states, envs, seed) if envs
                  else [("highway-fast-v0", s) for s in collect_states(states, seed)])
        train_tagged, held_tagged = split_states(tagged, holdout, seed)
    train_scenes, held = [s for _, s in train_tagged], [s for _, s in held_tagged]
    log(f"states: {len(train_scenes)} train, {len(held)} held out ({time.perf_counter() - t0:.0f} s)")
    # each env's own actions, which the prompts' previous action is drawn from (None: the five)
    own = {e: env_action_names(e) for e in envs} if envs else None
    if not saved:
        renderer = LlamaBackend(model, n_threads=settings.threads, adapter="none")
        examples = build_examples(train_scenes, variants, renderer.format_chat, seed, teachers, cap,
                                  actions=[own[t] for t, _ in train_tagged] if own else None)
        if not examples:
            raise FinetuneError(f"the {teacher} teacher gave no valid answer; check its backend")
        del renderer
        if work:
            save_work(work, key, train_tagged, held_tagged, examples)
    targets = Counter((ex.variant, ex.action) for ex in examples)
    peft_model, tok, result = _train_and_export(examples, model, gguf_out, settings, progress, log,
                                                work, save_every, init_adapter)
    report: dict[str, Any] = {
        "teacher": {v: t.model_id for v, t in teachers.items()},
        "styles": {v: teacher_style(v) for v in variants},
        "states": states, "train_states": len(train_scenes), "held_out_states": len(held),
        **({"envs": {e: {"train_states": sum(t == e for t, _ in train_tagged),
                         "held_out_states": sum(t == e for t, _ in held_tagged)} for e in envs}}
           if envs else {}),
        "cap": cap,
        **({"init_adapter": Path(init_adapter).name} if init_adapter else {}),
        "examples": len(examples), "targets": {f"{v}:{a}": c for (v, a), c in sorted(targets.items())},
        "settings": asdict(settings), "train": {k: v for k, v in asdict(result).items()
                                                 if k != "losses"},
        "final_loss": sum(result.losses[-20:]) / max(1, len(result.losses[-20:])),
        "adapter": str(gguf_out), "adapter_bytes": gguf_out.stat().st_size,
    }
    if verify:
        report["verify"] = verify_export(
            peft_model, tok, gguf_out, model, held[:verify], variants, settings.threads,
            actions=[own[t] for t, _ in held_tagged[:verify]] if own else None)
        log(f"verify: {report['verify']}")
    if eval_states != 0 and held:
        probe_scenes = held[:eval_states] if eval_states else held
        probed = held_tagged[:eval_states] if eval_states else held_tagged
        report["eval"] = agreement(probe_scenes, variants, model, gguf_out, settings.threads,
                                  teachers, groups=[t for t, _ in probed] if envs else None)
        if envs:  # counted from the same answers, not asked again
            report["eval_by_env"] = report["eval"].pop("by_group")
        if eval_base:
            report["eval_base"] = agreement(probe_scenes, variants, model, "none",
                                           settings.threads, teachers)
    if hf_out:
        report["hf_folder"] = str(export_hf(peft_model, tok, Path(hf_out)))
        log(f"merged Hugging Face folder: {report['hf_folder']}")
    if report_path:
        Path(report_path).parent.mkdir(parents=True, exist_ok=True)
        Path(report_path).write_text(json.dumps(report, indent=1))
    return report


def finetune_judge(episodes: int, out: Path, model: Path, seed: int = 0, holdout: float = 0.15,
                   settings: TrainSettings | None = None, progress: bool = True,
                   report_path: Path | None = None, log: Any = print, teacher: str = "rules",
                   teacher_options: dict[str, Any] | None = None,
                   objectives: tuple[str, ...] | None = None,
                   data_out: Path | None = None,
                   episodes_files: list[Path] | None = None) -> dict[str, Any]:
    """Record ``episodes`` from the training drivers, label each under every objective by
    ``teacher``, train the LoRA on the ``adapter-<objective>`` prompts, export it and measure
    it against the teacher on the held-out share; returns a report."""
    from offline_llmrl.backends.llama import LlamaBackend
    from offline_llmrl.finetune.judge import (
        JUDGE_OBJECTIVES,
        TRAIN_DRIVERS,
        evaluate_judge,
        judge_examples,
        label_episodes,
        llama_judge,
        load_episodes,
        record_episodes,
        save_episodes,
    )

    settings = settings or TrainSettings(seed=seed)
    objectives = tuple(objectives or JUDGE_OBJECTIVES)
    out = Path(out)
    gguf_out = out if out.suffix == ".gguf" else out.with_name(out.name + ".gguf")
    t0 = time.perf_counter()
    if episodes_files:  # judged episodes saved by an earlier run (--save-episodes)
        data = [d for f in episodes_files for d in load_episodes(Path(f))]
        if any(set(objectives) - set(d.verdicts) for d in data):
            raise FinetuneError(f"{episodes_files[0]}: its verdicts do not cover the objectives "
                                f"{', '.join(objectives)}")
    else:
        recorded = record_episodes(episodes, seed, TRAIN_DRIVERS)
        data = label_episodes(recorded, teacher, objectives, teacher_options)
    if not data:
        raise FinetuneError(f"the {teacher} judge gave no valid verdict; check its backend")
    if data_out:
        save_episodes(data, Path(data_out))
    train_eps, held = split_states(data, holdout, seed)  # by episode
    log(f"episodes: {len(train_eps)} train, {len(held)} held out ({time.perf_counter() - t0:.0f} s)")
    renderer = LlamaBackend(model, n_threads=settings.threads, adapter="none")
    examples = judge_examples(train_eps, renderer.format_chat, seed)
    del renderer
    targets = Counter((ex.variant, ex.action) for ex in examples)
    log(f"examples: {dict(targets)}")
    peft_model, tok, result = _train_and_export(examples, model, gguf_out, settings, progress, log)
    report: dict[str, Any] = {
        "task": "judge", "teacher": teacher, "objectives": list(objectives),
        "episodes_files": [str(f) for f in episodes_files or []],
        "episodes": len(data), "train_episodes": len(train_eps), "held_out_episodes": len(held),
        "teacher_yes_share": {o: sum(d.verdicts[o] for d in data) / len(data) for o in objectives},
        "examples": len(examples),
        "targets": {f"{v}:{a}": c for (v, a), c in sorted(targets.items())},
        "settings": asdict(settings),
        "train": {k: v for k, v in asdict(result).items() if k != "losses"},
        "final_loss": sum(result.losses[-20:]) / max(1, len(result.losses[-20:])),
        "adapter": str(gguf_out), "adapter_bytes": gguf_out.stat().st_size,
    }
    if held:
        report["eval"] = evaluate_judge(held, llama_judge(model, gguf_out, settings.threads),
                                        objectives, seed)
        report["eval_base"] = evaluate_judge(held, llama_judge(model, "none", settings.threads),
                                             objectives, seed)
    if report_path:
        Path(report_path).parent.mkdir(parents=True, exist_ok=True)
        Path(report_path).write_text(json.dumps(report, indent=1))
    return report
