"""A grid's trained agents for release: each finished run's small files, no replay buffers,
checkpoints, TensorBoard logs or videos, in the experiment folder layout, so that
``offline-llmrl evaluate <dest>/cells/<cell>__seed<k>`` reproduces its eval.json and
``offline-llmrl report <dest>`` rebuilds the tables (as rl-baselines3-zoo publishes agents).
Every run keeps ``config.yml``, ``summary.json``, ``eval.json`` and its training episodes
gzipped (``episodes.csv.gz``); ``model.zip`` only for the ``MODEL_SEEDS`` lowest seeds of each
cell: the other agents are trained again from the grid and their seed.
``policy_only``: each ``model.zip`` without its optimizer's moments (Adam's two per weight,
most of a small agent's file) and, for DQN, with its target network stored as the online
network's weights (one copy on disk: the target is only read by a training step, and SB3 copies
the online weights over it every ``target_update_interval`` steps anyway). The policy, and so
every evaluation figure, is the same, and SB3 loads it as before; only a run continued from it
starts its optimizer afresh, from a freshly synced target.
"""

from __future__ import annotations

import gzip
import io
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from offline_llmrl.experiments.grid import ExperimentError, load_experiment, run_dir
from offline_llmrl.experiments.report import build_report
from offline_llmrl.runs import RunFolder

RELEASE_FILES = ("model.zip", "config.yml", "summary.json", "eval.json", "episodes.csv")
MODEL_SEEDS = 3  # the cell's lowest seeds whose model.zip is released
GZIPPED = {"episodes.csv": "episodes.csv.gz"}  # released compressed, under this name
MAX_MB = 30.0  # what a release may weigh before it is refused (--max-mb 0: no limit)


@dataclass
class Release:
    dest: Path
    runs: int
    files: list[tuple[Path, Path]]  # (source, destination)
    bytes: int  # the run files copied
    total_bytes: int | None = None  # the whole release folder, report included (after writing)
    rewritten: dict[Path, bytes] = field(default_factory=dict)  # destination -> its new bytes

    def size(self, src: Path, dst: Path) -> int:
        return len(self.rewritten[dst]) if dst in self.rewritten else src.stat().st_size

    def by_file(self) -> dict[str, int]:
        sizes: dict[str, int] = {}
        for src, dst in self.files:
            sizes[dst.name] = sizes.get(dst.name, 0) + self.size(src, dst)
        return sizes


OPTIMIZER = "policy.optimizer.pth"  # SB3's optimizer state_dict inside model.zip
POLICY = "policy.pth"  # the policy's state_dict
TARGET, ONLINE = "q_net_target.", "q_net."  # DQN's two networks in it


def _target_as_online(state: dict) -> bool:
    """Point each of DQN's target-network entries at the online network's tensor of the same
    layer (torch.save then writes the weights once); False where ``state`` is no DQN policy."""
    pairs = {k: ONLINE + k[len(TARGET):] for k in state if k.startswith(TARGET)}
    if not pairs or any(o not in state or state[o].shape != state[t].shape
                        for t, o in pairs.items()):
        return False
    for t, o in pairs.items():
        state[t] = state[o]
    return True


def _emptied_optimizer(state: dict) -> bool:
    state["state"] = {}
    return True


# the entries of model.zip rewritten, and how (each edit says whether it changed the state)
EDITS = {OPTIMIZER: _emptied_optimizer, POLICY: _target_as_online}


def without_optimizer_state(model_zip: Path) -> bytes:
    """``model_zip`` with its optimizer's per-weight state emptied (``state: {}``, the state of
    an optimizer that has taken no step; its ``param_groups``, the settings, kept) and a DQN
    policy's target network stored as its online network; every other entry byte for byte, in
    its order."""
    import torch

    out = io.BytesIO()
    with zipfile.ZipFile(model_zip) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            edit = EDITS.get(info.filename)
            if edit is not None:
                state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
                if edit(state):
                    buf = io.BytesIO()
                    torch.save(state, buf)
                    data = buf.getvalue()
            dst.writestr(info, data)
    return out.getvalue()


def mb(n: int) -> str:
    return f"{n / 1e6:.2f} MB"


def gzipped(path: Path) -> bytes:
    """``path`` gzipped, the same bytes for the same file (no name or time in the header)."""
    return gzip.compress(path.read_bytes(), compresslevel=9, mtime=0)


def model_seeds(seeds: list[int], keep: int = MODEL_SEEDS) -> set[int]:
    """The seeds of a cell whose model.zip a release keeps: its ``keep`` lowest."""
    return set(sorted(seeds)[:keep])


def released_name(name: str, with_model: bool) -> str | None:
    """Where a run file goes in a release: its name, its gzipped name, or None (not kept)."""
    if name == "model.zip" and not with_model:
        return None
    return GZIPPED.get(name, name)


def plan_release(out: Path, dest: Path, policy_only: bool = False) -> Release:
    """The files of every evaluated run of the experiment folder ``out`` and where they go:
    model.zip for the ``MODEL_SEEDS`` lowest seeds of each cell that have one, episodes.csv gzipped
    (``policy_only``: each model.zip's new bytes, without its optimizer's state)."""
    out, dest = Path(out), Path(dest)
    grid = load_experiment(out)
    if dest.resolve() == out.resolve():
        raise ExperimentError(f"release into {dest}: that is the experiment folder itself; "
                              "pick another destination")
    if (dest / "grid.yml").is_file() and load_experiment(dest).name != grid.name:
        raise ExperimentError(f"{dest} holds the release of grid {load_experiment(dest).name!r}, "
                              f"not {grid.name!r}; pick another destination")
    files, runs = [], 0
    for c in grid.cells:
        # a run is in once evaluated, also one copied in from an earlier release without its
        # model.zip (the runner skips those too); the models kept are the lowest seeds' that
        # have one
        runs_of = {s: RunFolder(run_dir(out, c.name, s)) for s in c.seeds(grid.seeds)}
        done = [s for s, run in runs_of.items() if run.is_evaluated()]
        with_model = model_seeds([s for s in done if runs_of[s].model_file.is_file()])
        for seed in done:
            runs += 1
            source, target = runs_of[seed].path, run_dir(dest, c.name, seed)
            for name in RELEASE_FILES:
                src = source / name
                if not src.is_file() and name in GZIPPED:  # released already: gzipped there
                    src = source / GZIPPED[name]
                if src.is_file() and (kept := released_name(name, seed in with_model)) is not None:
                    files.append((src, target / kept))
    if not runs:
        raise ExperimentError(f"{out} has no finished run to release; run the grid first")
    rel = Release(dest=dest, runs=runs, files=files, bytes=0)
    rel.rewritten = {dst: gzipped(src) for src, dst in files if src.name in GZIPPED}
    if policy_only:
        rel.rewritten.update({dst: without_optimizer_state(src) for src, dst in files
                              if src.name == "model.zip"})
    rel.bytes = sum(rel.size(src, dst) for src, dst in files)
    return rel


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


def release(out: Path, dest: Path, max_mb: float = MAX_MB, dry_run: bool = False,
            log: Callable[[str], None] = print, policy_only: bool = False) -> Release:
    """Copy the release files of ``out``'s finished runs and its grid.yml to ``dest`` and build
    the report there from them (no videos). Refused, before anything is written, when the run
    files weigh more than ``max_mb`` (0: no limit); ``dry_run`` only measures."""
    rel = plan_release(out, dest, policy_only)
    sizes = ", ".join(f"{k} {mb(v)}" for k, v in sorted(rel.by_file().items()))
    log(f"{rel.runs} runs, {len(rel.files)} files, {mb(rel.bytes)} ({sizes})")
    if max_mb and rel.bytes > max_mb * 1e6:
        raise ExperimentError(f"the release of {out} weighs {mb(rel.bytes)}, over --max-mb "
                              f"{max_mb:g}; release fewer cells or raise --max-mb")
    if dry_run:
        return rel
    for src, dst in rel.files:
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst in rel.rewritten:
            dst.write_bytes(rel.rewritten[dst])
            shutil.copystat(src, dst)
        else:
            shutil.copy2(src, dst)
    for folder in {dst.parent for _, dst in rel.files}:  # what an earlier release left there
        kept = {dst.name for _, dst in rel.files if dst.parent == folder}
        for name in {*RELEASE_FILES, *GZIPPED.values()} - kept:
            (folder / name).unlink(missing_ok=True)
    shutil.copy2(Path(out) / "grid.yml", Path(dest) / "grid.yml")
    build_report(dest, video=False, log=log)
    rel.total_bytes = folder_bytes(dest)
    return rel
