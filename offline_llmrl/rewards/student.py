"""The reward student: a tiny ensemble that predicts a backend's answer from the scene's features.

Features, not prompt text: the ego's speed and lanes, each neighbouring lane's nearest vehicles
ahead and behind, the safety flags under the prompt style's headways, which lane has more room,
the available actions and the last action. The prompt's identity is kept with the student (a
student of one prompt never answers for another), not fed to it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from offline_llmrl.actions import ACTIONS
from offline_llmrl.paths import data_dir
from offline_llmrl.rewards import RewardError
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    VIEW_RANGE,
    Headways,
    Neighbour,
    Scene,
    room,
    safety_with,
    target_room,
)

FEATURES_VERSION = 1  # bump when the layout below changes: older students are refused
SPEED_SCALE = 30.0  # [m/s]
REL_SPEED_SCALE = 10.0  # [m/s]
LAST_ACTIONS = (*ACTIONS, None)


def _neighbour(nb: Neighbour | None, ego_speed: float) -> list[float]:
    if nb is None:
        return [0.0, 1.0, 0.0]
    rel = max(-3.0, min(3.0, (nb.speed - ego_speed) / REL_SPEED_SCALE))
    return [1.0, min(nb.distance, VIEW_RANGE) / VIEW_RANGE, rel]


def scene_features(scene: Scene, last_action: str | None,
                   headways: Headways = DEFAULT_HEADWAYS) -> np.ndarray:
    """The student's input for one state (``N_FEATURES`` floats)."""
    ego = scene.ego
    x = [ego.speed / SPEED_SCALE, float(ego.lane == 0), float(ego.lane == len(scene.lanes) - 1)]
    for offset in (-1, 0, 1):
        lane = scene.lane(ego.lane + offset)
        if lane is None:
            x += [0.0] + [0.0, 1.0, 0.0] * 2
        else:
            x += [1.0, *_neighbour(lane.ahead, ego.speed), *_neighbour(lane.behind, ego.speed)]
    s = safety_with(scene, headways)
    x += [float(bool(s.lane_left)), float(bool(s.lane_right)), float(s.accelerate),
          float(s.keep_speed), float(s.decelerate)]
    here = room(scene, ego.lane)
    x += [float(target_room(scene, a) > here) for a in ("LANE_LEFT", "LANE_RIGHT")]
    x += [float(a in scene.available_actions) for a in ACTIONS]
    x += [float(last_action == a) for a in LAST_ACTIONS]
    return np.asarray(x, dtype=np.float32)


N_FEATURES = 3 + 3 * 7 + 5 + 2 + len(ACTIONS) + len(LAST_ACTIONS)


def available_mask(scene: Scene) -> np.ndarray:
    return np.asarray([a in scene.available_actions for a in ACTIONS], dtype=bool)


@dataclass(frozen=True)
class Prediction:
    best: str
    second: str
    confidence: float  # the ensemble's mean probability of ``best``
    disagreement: float  # share of members whose own first choice is not ``best``


class _Member(nn.Module):
    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU())
        self.best = nn.Linear(hidden, len(ACTIONS))
        self.second = nn.Linear(hidden, len(ACTIONS))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.body(x)
        return self.best(h), self.second(h)


class RewardStudent:
    """An ensemble of tiny MLPs trained online on the labels a backend gave.

    ``identity`` names what it learned (backend, model and prompt); a student is only reused
    for the same identity and feature layout.
    """

    def __init__(self, identity: str, members: int = 5, hidden: int = 32, lr: float = 3e-3,
                 seed: int = 0) -> None:
        self.identity = identity
        self.config = {"members": members, "hidden": hidden, "lr": lr, "seed": seed}
        self._gen = torch.Generator().manual_seed(seed)
        torch_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        self.members = nn.ModuleList(_Member(hidden) for _ in range(members))
        torch.random.set_rng_state(torch_state)  # the agent's own randomness stays as it was
        self.opt = torch.optim.Adam(self.members.parameters(), lr=lr)
        self.x: list[np.ndarray] = []
        self.mask: list[np.ndarray] = []
        self.best: list[int] = []
        self.second: list[int] = []  # -1: no second answer given
        self.updates = 0

    @property
    def labels(self) -> int:
        return len(self.best)

    def add(self, x: np.ndarray, mask: np.ndarray, best: str, second: str | None) -> None:
        """One label; answers outside ``ACTIONS`` (a failed call) are not labels."""
        if best not in ACTIONS:
            return
        self.x.append(x)
        self.mask.append(mask)
        self.best.append(ACTIONS.index(best))
        self.second.append(ACTIONS.index(second) if second in ACTIONS else -1)

    def fit(self, steps: int = 30, batch: int = 64) -> None:
        """A few Adam steps; each member sees its own bootstrap draw of the labels."""
        n = self.labels
        if n == 0:
            return
        x = torch.from_numpy(np.stack(self.x))
        mask = torch.from_numpy(np.stack(self.mask))
        best = torch.tensor(self.best)
        second = torch.tensor(self.second)
        for _ in range(steps):
            loss = torch.zeros(())
            for m in self.members:
                idx = torch.randint(n, (min(batch, n),), generator=self._gen)
                lb, ls = m(x[idx])
                lb = lb.masked_fill(~mask[idx], -1e9)
                loss = loss + nn.functional.cross_entropy(lb, best[idx])
                has = second[idx] >= 0
                if bool(has.any()):
                    ls = ls.masked_fill(~mask[idx], -1e9)
                    loss = loss + 0.5 * nn.functional.cross_entropy(ls[has], second[idx][has])
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        self.updates += steps

    @torch.no_grad()
    def predict(self, x: np.ndarray, mask: np.ndarray) -> Prediction:
        xt = torch.from_numpy(x)[None]
        mt = torch.from_numpy(mask)[None]
        pb, ps, firsts = [], [], []
        for m in self.members:
            lb, ls = m(xt)
            p = torch.softmax(lb.masked_fill(~mt, -1e9), -1)[0]
            pb.append(p)
            ps.append(torch.softmax(ls.masked_fill(~mt, -1e9), -1)[0])
            firsts.append(int(p.argmax()))
        mean = torch.stack(pb).mean(0)
        best = int(mean.argmax())
        second_p = torch.stack(ps).mean(0)
        if mask.sum() > 1:
            second_p[best] = -1.0
        second = int(second_p.argmax())
        return Prediction(best=ACTIONS[best], second=ACTIONS[second],
                          confidence=float(mean[best]),
                          disagreement=sum(f != best for f in firsts) / len(firsts))

    def state(self) -> dict[str, Any]:
        return {"version": FEATURES_VERSION, "n_features": N_FEATURES, "identity": self.identity,
                "config": self.config, "weights": self.members.state_dict(),
                "opt": self.opt.state_dict(), "updates": self.updates,
                "x": np.stack(self.x) if self.x else np.zeros((0, N_FEATURES), np.float32),
                "mask": np.stack(self.mask) if self.mask else np.zeros((0, len(ACTIONS)), bool),
                "best": list(self.best), "second": list(self.second)}

    def save(self, path: Path) -> None:
        tmp = Path(path).with_suffix(".tmp")
        torch.save(self.state(), tmp)
        tmp.replace(path)  # a killed save leaves the previous student whole

    @classmethod
    def load(cls, path: Path, identity: str) -> RewardStudent:
        """A saved student, refused when it learned another identity or feature layout."""
        try:
            st = torch.load(path, weights_only=False)
        except (OSError, RuntimeError, EOFError) as e:
            raise RewardError(f"{path}: not a reward student ({type(e).__name__}); "
                              "train one with `offline-llmrl train`") from None
        if st.get("version") != FEATURES_VERSION or st.get("n_features") != N_FEATURES:
            raise RewardError(f"{path}: a reward student of feature layout {st.get('version')}, "
                              f"this version reads layout {FEATURES_VERSION}; train a new one")
        if st.get("identity") != identity:
            raise RewardError(f"{path}: the reward student learned {st.get('identity')!r}, this "
                              f"run asks {identity!r}; use a student of the same backend, model "
                              "and prompt")
        student = cls(identity, **st["config"])
        student.members.load_state_dict(st["weights"])
        student.opt.load_state_dict(st["opt"])
        student.updates = int(st["updates"])
        student.x = list(st["x"])
        student.mask = list(st["mask"])
        student.best, student.second = list(st["best"]), list(st["second"])
        return student


def shipped_name(identity: str) -> str:
    """The file name of the student shipped for ``identity`` in ``models/students/``."""
    return f"{hashlib.sha256(identity.encode()).hexdigest()[:16]}.pt"


def shipped_student(identity: str) -> Path | None:
    """The pre-fit student shipped for ``identity`` (the bundled model under one prompt), if
    this installation has one of this feature layout."""
    try:
        path = data_dir("models") / "students" / shipped_name(identity)
    except FileNotFoundError:
        return None
    if not path.is_file():
        return None
    try:
        st = torch.load(path, weights_only=False)
    except (OSError, RuntimeError, EOFError):
        return None
    if st.get("version") != FEATURES_VERSION or st.get("identity") != identity:
        return None
    return path
