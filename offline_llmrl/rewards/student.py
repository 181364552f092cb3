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
from offline_llmrl.projection import (
    GIVES_UP,
    LATE,
    LEVELS,
    Horizon,
    rank_projections,
    route_spare,
    spare_cost,
)
from offline_llmrl.prompts import PromptTemplate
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
# a ``lookahead`` scene's block after it (each action's projected level, time to collision,
# headway and "more room" mark: what that prompt shows); its own version, so the students of
# the other scene formats stay valid when it changes
LOOKAHEAD_VERSION = 1
# and after that the route block (where the scene has a goal, each action's route cost and
# spare: what the look-ahead's "on route" / "late for the goal" / "gives up the goal" marks
# say; zeros without a goal). A student saved before it (``N_FEATURES + N_LOOKAHEAD``) still
# loads and reads the features before it: it is route-blind, as it was fitted
ROUTE_VERSION = 1
ROUTE_SPARE_SCALE = 4.0  # [s]
TTC_SCALE = 10.0  # [s]
HEADWAY_SCALE = 5.0  # [s]
SPEED_SCALE = 30.0  # [m/s]
REL_SPEED_SCALE = 10.0  # [m/s]
LAST_ACTIONS = (*ACTIONS, None)


def _neighbour(nb: Neighbour | None, ego_speed: float) -> list[float]:
    if nb is None:
        return [0.0, 1.0, 0.0]
    rel = max(-3.0, min(3.0, (nb.velocity - ego_speed) / REL_SPEED_SCALE))  # oncoming: < 0
    return [1.0, min(nb.distance, VIEW_RANGE) / VIEW_RANGE, rel]


def lookahead_features(scene: Scene, horizon: Horizon) -> list[float]:
    """Per action (``ACTIONS`` order): its projected level one-hot (clear, tight, very tight,
    crash), its smallest time to collision and headway (scaled, 1: none) and the "more room"
    mark, as the ``lookahead`` scene shows them; zeros for an unavailable action."""
    ranked = {p.action: p for p in rank_projections(scene, horizon)}
    changes = {a: target_room(scene, a) for a in ("LANE_LEFT", "LANE_RIGHT") if a in ranked}
    x: list[float] = []
    for a in ACTIONS:
        p = ranked.get(a)
        if p is None:
            x += [0.0] * PER_ACTION
            continue
        x += [float(p.level == i) for i in range(len(LEVELS))]
        x.append(1.0 if p.min_ttc is None else min(p.min_ttc, TTC_SCALE) / TTC_SCALE)
        x.append(1.0 if p.min_headway is None else min(p.min_headway, HEADWAY_SCALE) / HEADWAY_SCALE)
        x.append(float(len(changes) == 2 and a in changes and changes[a] > min(changes.values())))
    return x


def route_features(scene: Scene) -> list[float]:
    """The scene has a goal; then per action (``ACTIONS`` order) late for it, gives it up, and
    its spare (clipped to ``ROUTE_SPARE_SCALE`` either way, scaled); zeros for an unavailable
    action and for a scene without a goal."""
    if scene.goal is None:
        return [0.0] * N_ROUTE
    x = [1.0]
    for a in ACTIONS:
        if a not in scene.available_actions:
            x += [0.0] * PER_ROUTE
            continue
        spare = route_spare(scene, a)
        cost = spare_cost(spare)
        clipped = max(-ROUTE_SPARE_SCALE, min(ROUTE_SPARE_SCALE, spare))
        x += [float(cost == LATE), float(cost == GIVES_UP), clipped / ROUTE_SPARE_SCALE]
    return x


def scene_features(scene: Scene, last_action: str | None,
                   headways: Headways = DEFAULT_HEADWAYS, horizon: Horizon | None = None
                   ) -> np.ndarray:
    """The student's input for one state (``N_FEATURES`` floats; with ``horizon``, a
    ``lookahead`` scene's, ``N_LOOKAHEAD`` and ``N_ROUTE`` more)."""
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
    if horizon is not None:
        x += lookahead_features(scene, horizon) + route_features(scene)
    return np.asarray(x, dtype=np.float32)


N_FEATURES = 3 + 3 * 7 + 5 + 2 + len(ACTIONS) + len(LAST_ACTIONS)
PER_ACTION = len(LEVELS) + 3
N_LOOKAHEAD = len(ACTIONS) * PER_ACTION
PER_ROUTE = 3
N_ROUTE = 1 + len(ACTIONS) * PER_ROUTE
# the layouts a student may read: the plain scene's, a look-ahead scene's before the route
# block (route-blind, as the students fitted before it), and with it
LAYOUTS = (N_FEATURES, N_FEATURES + N_LOOKAHEAD, N_FEATURES + N_LOOKAHEAD + N_ROUTE)


def feature_spec(template: PromptTemplate) -> tuple[Headways, Horizon | None]:
    """What the student of ``template`` reads: its style's headways, and for a ``lookahead``
    scene its horizon (the look-ahead block)."""
    return template.headways, template.horizon if template.scene_format == "lookahead" else None


def n_features(template: PromptTemplate) -> int:
    """What a new student of ``template`` reads."""
    return N_FEATURES + (N_LOOKAHEAD + N_ROUTE if feature_spec(template)[1] is not None else 0)


def reads(template: PromptTemplate, n: int) -> bool:
    """A student of ``n`` features can answer for ``template``: the layout a new one gets,
    or a look-ahead scene's route-blind one (the first ``n`` of its features)."""
    return n == n_features(template) or (
        n == N_FEATURES + N_LOOKAHEAD and feature_spec(template)[1] is not None)


def available_mask(scene: Scene) -> np.ndarray:
    return np.asarray([a in scene.available_actions for a in ACTIONS], dtype=bool)


@dataclass(frozen=True)
class Prediction:
    best: str
    second: str
    confidence: float  # the ensemble's mean probability of ``best``
    disagreement: float  # share of members whose own first choice is not ``best``


class _Member(nn.Module):
    """One member's layout: how a student's weights are initialised and saved."""

    def __init__(self, hidden: int, inputs: int = N_FEATURES) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU())
        self.best = nn.Linear(hidden, len(ACTIONS))
        self.second = nn.Linear(hidden, len(ACTIONS))


# a member's parameters in ``_Member`` order (the saved layout), one stacked tensor each
_LAYERS = ("body.0.weight", "body.0.bias", "body.2.weight", "body.2.bias",
           "best.weight", "best.bias", "second.weight", "second.bias")


class _Ensemble(nn.Module):
    """Every member at once: each ``_Member`` parameter stacked over the members, so one
    batched matmul runs them all (the same sums as member by member, a few times fewer ops)."""

    def __init__(self, members: list[_Member]) -> None:
        super().__init__()
        self.size = len(members)
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([m.state_dict()[k] for m in members]).detach().clone())
            for k in _LAYERS)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x``: (members, batch, features) -> each member's (best, second) logits."""
        w1, b1, w2, b2, wb, bb, ws, bs = self.weights
        h = torch.relu(torch.baddbmm(b1[:, None], x, w1.transpose(1, 2)))
        h = torch.relu(torch.baddbmm(b2[:, None], h, w2.transpose(1, 2)))
        return (torch.baddbmm(bb[:, None], h, wb.transpose(1, 2)),
                torch.baddbmm(bs[:, None], h, ws.transpose(1, 2)))

    def member_state(self) -> dict[str, torch.Tensor]:
        """The saved layout: ``ModuleList`` of ``_Member`` keys (``"0.body.0.weight"``, ...)."""
        return {f"{i}.{k}": w[i].detach().clone()
                for i in range(self.size) for k, w in zip(_LAYERS, self.weights, strict=True)}

    def load_member_state(self, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for k, w in zip(_LAYERS, self.weights, strict=True):
                w.copy_(torch.stack([state[f"{i}.{k}"] for i in range(self.size)]))


def _opt_to_members(opt_state: dict[str, Any], size: int) -> dict[str, Any]:
    """An Adam state over the stacked tensors as the saved one over each member's own: param
    ``i * len(_LAYERS) + k`` is member i's layer k."""
    state = {}
    for k in range(len(_LAYERS)):
        st = opt_state["state"].get(k)
        if st is None:
            continue
        for i in range(size):
            state[i * len(_LAYERS) + k] = {
                n: (v.clone() if n == "step" else v[i].clone()) for n, v in st.items()}
    groups = [{**g, "params": list(range(size * len(_LAYERS)))} for g in opt_state["param_groups"]]
    return {"state": state, "param_groups": groups}


def _opt_from_members(saved: dict[str, Any], size: int) -> dict[str, Any]:
    state = {}
    for k in range(len(_LAYERS)):
        per = [saved["state"].get(i * len(_LAYERS) + k) for i in range(size)]
        if any(p is None for p in per):
            continue
        state[k] = {n: (per[0][n].clone() if n == "step" else torch.stack([p[n] for p in per]))
                    for n in per[0]}
    groups = [{**g, "params": list(range(len(_LAYERS)))} for g in saved["param_groups"]]
    return {"state": state, "param_groups": groups}


class RewardStudent:
    """An ensemble of tiny MLPs trained online on the labels a backend gave.

    ``identity`` names what it learned (backend, model and prompt); a student is only reused
    for the same identity and feature layout.
    """

    def __init__(self, identity: str, members: int = 5, hidden: int = 32, lr: float = 3e-3,
                 seed: int = 0, n_features: int = N_FEATURES) -> None:
        if n_features not in LAYOUTS:
            raise RewardError(f"a reward student reads {', '.join(map(str, LAYOUTS))} "
                              f"features, not {n_features}")
        self.identity = identity
        self.n_features = n_features
        self.config = {"members": members, "hidden": hidden, "lr": lr, "seed": seed,
                       "n_features": n_features}
        self._gen = torch.Generator().manual_seed(seed)
        torch_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        self.members = _Ensemble([_Member(hidden, n_features) for _ in range(members)])
        torch.random.set_rng_state(torch_state)  # the agent's own randomness stays as it was
        self.opt = torch.optim.Adam(self.members.parameters(), lr=lr)
        self.x: list[np.ndarray] = []
        self.mask: list[np.ndarray] = []
        self.best: list[int] = []
        self.second: list[int] = []  # -1: no second answer given
        self.updates = 0
        self._stacked: tuple[torch.Tensor, ...] | None = None  # the labels as tensors
        self._stacked_n = 0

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

    def _tensors(self) -> tuple[torch.Tensor, ...]:
        """The labels as tensors, extended with the labels added since the last fit."""
        n = self.labels
        if self._stacked is None or self._stacked_n > n:
            self._stacked, self._stacked_n = None, 0
        if self._stacked_n < n:
            new = slice(self._stacked_n, n)
            parts = (torch.from_numpy(np.stack(self.x[new])),
                     torch.from_numpy(np.stack(self.mask[new])),
                     torch.tensor(self.best[new]), torch.tensor(self.second[new]))
            self._stacked = parts if self._stacked is None else tuple(
                torch.cat([a, b]) for a, b in zip(self._stacked, parts, strict=True))
            self._stacked_n = n
        return self._stacked

    def fit(self, steps: int = 30, batch: int = 64) -> None:
        """A few Adam steps; each member sees its own bootstrap draw of the labels."""
        n = self.labels
        if n == 0:
            return
        x, mask, best, second = self._tensors()
        size = self.members.size
        for _ in range(steps):
            idx = torch.randint(n, (size, min(batch, n)), generator=self._gen)
            lb, ls = self.members(x[idx])
            m, b, s = mask[idx], best[idx], second[idx]
            lb = lb.masked_fill(~m, -1e9)
            ls = ls.masked_fill(~m, -1e9)
            # each member's mean over its own draw, summed over the members
            loss = nn.functional.cross_entropy(lb.flatten(0, 1), b.flatten(),
                                               reduction="none").view(size, -1).mean(1).sum()
            has = s >= 0
            if bool(has.any()):
                ce2 = nn.functional.cross_entropy(ls.flatten(0, 1), s.clamp(min=0).flatten(),
                                                  reduction="none").view(size, -1)
                loss = loss + 0.5 * ((ce2 * has).sum(1) / has.sum(1).clamp(min=1)).sum()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        self.updates += steps

    @torch.no_grad()
    def predict(self, x: np.ndarray, mask: np.ndarray) -> Prediction:
        size = self.members.size
        lb, ls = self.members(torch.from_numpy(x)[None, None].expand(size, 1, -1))
        mt = torch.from_numpy(mask)[None]
        pb = torch.softmax(lb[:, 0].masked_fill(~mt, -1e9), -1)
        firsts = pb.argmax(-1)
        mean = pb.mean(0)
        best = int(mean.argmax())
        second_p = torch.softmax(ls[:, 0].masked_fill(~mt, -1e9), -1).mean(0)
        if mask.sum() > 1:
            second_p[best] = -1.0
        second = int(second_p.argmax())
        return Prediction(best=ACTIONS[best], second=ACTIONS[second],
                          confidence=float(mean[best]),
                          disagreement=float((firsts != best).sum()) / size)

    def state(self) -> dict[str, Any]:
        return {"version": FEATURES_VERSION, "lookahead_version": LOOKAHEAD_VERSION,
                **({"route_version": ROUTE_VERSION} if self.n_features == LAYOUTS[2] else {}),
                "n_features": self.n_features, "identity": self.identity,
                "config": self.config, "weights": self.members.member_state(),
                "opt": _opt_to_members(self.opt.state_dict(), self.members.size),
                "updates": self.updates,
                "x": np.stack(self.x) if self.x else np.zeros((0, self.n_features), np.float32),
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
        if not _current_layout(st):
            raise RewardError(f"{path}: a reward student of feature layout {st.get('version')}, "
                              f"this version reads layout {FEATURES_VERSION}; train a new one")
        if st.get("identity") != identity:
            raise RewardError(f"{path}: the reward student learned {st.get('identity')!r}, this "
                              f"run asks {identity!r}; use a student of the same backend, model "
                              "and prompt")
        student = cls(identity, **st["config"])
        student.members.load_member_state(st["weights"])
        student.opt.load_state_dict(_opt_from_members(st["opt"], student.members.size))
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
    if not _current_layout(st) or st.get("identity") != identity:
        return None
    return path


def _current_layout(st: dict[str, Any]) -> bool:
    """A saved student of this version's feature layout (its look-ahead block's too)."""
    n = st.get("n_features")
    return st.get("version") == FEATURES_VERSION and (
        n == N_FEATURES or (n in LAYOUTS[1:]
                            and st.get("lookahead_version") == LOOKAHEAD_VERSION
                            and (n == LAYOUTS[1] or st.get("route_version") == ROUTE_VERSION)))
