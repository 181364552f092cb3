"""Evaluation episodes as videos, rendered offscreen from highway-env's ``rgb_array`` mode."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from offline_llmrl.config import TrainConfig
from offline_llmrl.env import episode_steps, make_raw_env
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.runs import Policy, RunFolder

# Before pygame opens a display: no window and no X server needed.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

FORMATS = ("auto", "mp4", "gif")


class VideoError(OfflineLLMRLError):
    """A video that cannot be made; the message names the fix."""


class _FrameCollector:
    """Stands in for gymnasium's RecordVideo so highway-env hands over its in-between frames."""

    frames_per_sec = 0

    def __init__(self, env: Any, frames: list[np.ndarray]) -> None:
        self.env = env
        self.frames = frames

    def _capture_frame(self) -> None:
        self.frames.append(_frame(self.env))


def ffmpeg_exe() -> str | None:
    """The ffmpeg of ``imageio-ffmpeg`` if installed, else one on PATH, else None."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return shutil.which("ffmpeg")


def _frame(env: Any) -> np.ndarray:
    img = env.render()
    viewer = env.unwrapped.viewer
    # highway-env skips drawing under SDL_VIDEODRIVER=dummy; offscreen surfaces still work.
    if viewer is not None and not viewer.enabled:
        viewer.enabled = True
        img = env.render()
    return np.asarray(img, dtype=np.uint8)


def episode_frames(policy: Policy, env_id: str, env_config: dict[str, Any] | None,
                   seed: int) -> tuple[list[np.ndarray], int, dict[str, Any]]:
    """Frames of one seeded episode of ``policy(obs) -> action``, with fps and a summary."""
    env = make_raw_env(env_id, {**(env_config or {}), "offscreen_rendering": True},
                       render_mode="rgb_array")
    frames: list[np.ndarray] = []
    started = False

    def act(obs: Any) -> int:
        nonlocal started
        if not started:  # the frame after reset
            frames.append(_frame(env))
            started = True
        return policy(obs)

    try:
        uenv = env.unwrapped
        uenv.set_record_video_wrapper(_FrameCollector(env, frames))
        fps = int(uenv.metadata.get("render_fps") or 10)
        total, steps = 0.0, 0
        for _, r, *_ in episode_steps(env, act, seed):
            frames.append(_frame(env))
            total += r
            steps += 1
        crashed = bool(uenv.vehicle.crashed)
    finally:
        env.close()
    return frames, fps, {"env_return": total, "steps": steps, "collision": crashed, "seed": seed}


def _even(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_mp4(frames: list[np.ndarray], path: Path, fps: int, exe: str) -> Path:
    """H.264 in yuv420p with the index up front, which every browser plays."""
    frames = [_even(f) for f in frames]
    h, w = frames[0].shape[:2]
    cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-an", "-c:v", "libx264",
           "-preset", "veryfast", "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(path)]
    proc = subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames),
                          capture_output=True, check=False)
    if proc.returncode != 0:
        raise VideoError(f"ffmpeg failed on {path}: {proc.stderr.decode(errors='replace').strip()}")
    return path


def write_gif(frames: list[np.ndarray], path: Path, fps: int) -> Path:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=max(int(1000 / max(fps, 1)), 20), optimize=False)
    return path


def write_video(frames: list[np.ndarray], stem: Path, fps: int, fmt: str = "auto") -> Path:
    """``stem``.mp4 where an ffmpeg encoder is installed, else ``stem``.gif (``fmt`` forces one)."""
    if fmt not in FORMATS:
        raise VideoError(f"unknown video format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if not frames:
        raise VideoError("no frames to write")
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    exe = ffmpeg_exe() if fmt in ("auto", "mp4") else None
    if fmt == "mp4" and exe is None:
        raise VideoError("mp4 needs an ffmpeg encoder: pip install imageio-ffmpeg (or use gif)")
    if exe is not None:
        try:
            return write_mp4(frames, stem.with_suffix(".mp4"), fps, exe)
        except VideoError:
            if fmt == "mp4":
                raise
    return write_gif(frames, stem.with_suffix(".gif"), fps)


def record_episode(run: RunFolder, seed: int, stem: Path, fmt: str = "auto",
                   cfg: TrainConfig | None = None) -> Path:
    """One seeded evaluation episode of a run folder's agent as a video at ``stem`` + suffix."""
    cfg = cfg or run.load_config()
    frames, fps, _ = episode_frames(run.policy(cfg), cfg.env_id, cfg.env_config, seed)
    return write_video(frames, stem, fps, fmt)


def record_run(run: Path, out_dir: Path, episodes: int = 1, seed: int = 100,
               fmt: str = "auto", name: str | None = None) -> list[Path]:
    """Evaluation episodes of a run folder's agent (seeds ``seed``, ``seed+1``, ...) as videos."""
    if episodes <= 0:
        raise VideoError(f"--episodes must be positive, got {episodes}")
    folder = RunFolder(Path(run)).require()
    cfg = folder.load_config()
    base = name or folder.path.resolve().name
    return [record_episode(folder, seed + ep, Path(out_dir) / f"{base}-seed{seed + ep}", fmt, cfg)
            for ep in range(episodes)]
