"""The reward student's batched ensemble and when the labeller fits it (no model needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import Counting, budget_labeller, load_script

from offline_llmrl.actions import ACTIONS
from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.cache import CachedBackend, DecisionCache
from offline_llmrl.probe import rollout_scenes
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards.student import (
    RewardStudent,
    _Member,
    available_mask,
    scene_features,
    shipped_student,
)

TEMPLATE = PromptTemplate.load("default")


@pytest.fixture(scope="module")
def scenes():
    return rollout_scenes(80, seed=5)


@pytest.fixture(scope="module")
def rows(scenes):
    """(features, mask, best, second) of each scene, as the rules backend answers it."""
    rules = RulesBackend()
    out = []
    for scene, last in scenes:
        d = rules.decide(TEMPLATE.render(scene, last, "two"))
        out.append((scene_features(scene, last), available_mask(scene), d.best, d.second))
    return out


def test_the_batched_ensemble_is_each_member_on_its_own(rows):
    """Every member's logits from the stacked weights equal that member's own layers run
    alone, loaded from the saved (per-member) layout."""
    student = RewardStudent("t", seed=3)
    rows = rows[:40]
    for row in rows:
        student.add(*row)
    student.fit(steps=20)
    weights = student.state()["weights"]
    x = torch.from_numpy(np.stack([r[0] for r in rows]))
    lb, ls = student.members(x[None].expand(student.members.size, -1, -1))
    for i in range(student.members.size):
        m = _Member(32)
        m.load_state_dict({k[len(f"{i}."):]: v for k, v in weights.items()
                           if k.startswith(f"{i}.")})
        h = m.body(x)
        assert torch.allclose(lb[i], m.best(h), atol=1e-5)
        assert torch.allclose(ls[i], m.second(h), atol=1e-5)
    # the members differ (their own initial weights and bootstrap draws), else it is no ensemble
    assert not torch.allclose(lb[0], lb[1], atol=1e-3)


def test_a_saved_student_comes_back_the_same_and_keeps_learning(tmp_path, rows):
    student = RewardStudent("t", seed=1)
    rows = rows[40:80]
    for row in rows:
        student.add(*row)
    student.fit(steps=30)
    student.save(tmp_path / "s.pt")
    back = RewardStudent.load(tmp_path / "s.pt", "t")
    for x, m, _, _ in rows:
        assert back.predict(x, m) == student.predict(x, m)
    # the optimiser's moments came back too: from the same draws, the next steps are the same
    student._gen = torch.Generator().manual_seed(7)
    back._gen = torch.Generator().manual_seed(7)
    student.fit(steps=5)
    back.fit(steps=5)
    for x, m, _, _ in rows[:10]:
        assert back.predict(x, m).confidence == student.predict(x, m).confidence


def test_the_shipped_student_loads_and_answers_its_own_labels():
    """The pre-fit student shipped for the bundled model (saved member by member) loads into
    the batched ensemble and agrees with most of the labels it was fit on."""
    path = next((Path(__file__).parents[1] / "models" / "students").glob("*.pt"))
    identity = torch.load(path, weights_only=False)["identity"]
    assert shipped_student(identity) is not None
    student = RewardStudent.load(path, identity)
    n = min(400, student.labels)
    agree = sum(student.predict(student.x[i], student.mask[i]).best == ACTIONS[student.best[i]]
                for i in range(n)) / n
    assert agree >= 0.9, agree


def test_a_cache_hit_the_student_already_answers_is_kept_but_fits_nothing(tmp_path, scenes):
    """Hits are labels either way; only those the student would have answered otherwise (and
    fresh answers) count toward the next fit."""
    backend = CachedBackend(Counting(), DecisionCache(tmp_path / "c.sqlite"))
    requests = [TEMPLATE.render(s, last) for s, last in scenes[:80]]
    for r in requests:
        backend.decide(r)  # every state in the cache
    taught = RewardStudent("t", seed=0)
    for r in requests:
        d = backend.lookup(r)
        taught.add(scene_features(r.scene, r.last_action), available_mask(r.scene), d.best,
                   d.second)
    taught.fit(steps=400)
    lab = budget_labeller(backend, taught, TEMPLATE, budget=0.05, audit=0.0, min_labels=8)
    known = sum(taught.predict(scene_features(r.scene, r.last_action),
                               available_mask(r.scene)).best == backend.lookup(r).best
                for r in requests)
    labels, updates = taught.labels, taught.updates
    for r in requests:
        assert lab.label(r).source == "cache"
    lab.close()
    assert taught.labels == labels + len(requests)  # every hit is kept
    news = len(requests) - known
    assert known >= 60  # most of them it already answers
    # one fit per fit_every labels that were news, and none for the rest
    assert taught.updates - updates <= (news // lab.fit_every + 1) * lab.fit_steps
    assert taught.updates - updates < (len(requests) // lab.fit_every) * lab.fit_steps

    # a student still in its cold start has no answer: every hit is news to it
    fresh = RewardStudent("t", seed=0)
    lab = budget_labeller(backend, fresh, TEMPLATE, budget=0.05, audit=0.0, min_labels=10**6)
    for r in requests:
        lab.label(r)
    lab.close()
    assert fresh.updates == (len(requests) // lab.fit_every) * lab.fit_steps


@pytest.mark.slow
def test_fit_student_labels_the_scenarios_with_an_adapter_and_reads_their_route(tmp_path):
    """``scripts/fit_student.py --envs A,B --adapter X``: the bundled model with that adapter
    labels episodes of both envs in turn, and the student it writes has the look-ahead
    layout with the route block, under the identity a run with that adapter asks for."""
    import json
    import subprocess
    import sys

    from offline_llmrl.backends import backend_from_name
    from offline_llmrl.config import llm_options
    from offline_llmrl.models import default_adapter_path, default_model_path
    from offline_llmrl.rewards.amortized import student_identity
    from offline_llmrl.rewards.student import LAYOUTS, RewardStudent, shipped_name

    if not default_model_path().exists() or default_adapter_path("highway-135m-mix.gguf") is None:
        pytest.skip("the bundled model or the mix adapter is not in this installation")
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "students"
    res = subprocess.run(
        [sys.executable, str(root / "scripts/fit_student.py"), "--prompt",
         "adapter-lookahead-conservative", "--adapter", "highway-135m-mix.gguf", "--envs",
         "exit-v0,roundabout-v0", "--states", "40", "--fit-steps", "20", "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    (report,) = [json.loads(p.read_text()) for p in out.glob("*.report.json")]
    assert report["env_ids"] == ["exit-v0", "roundabout-v0"] and report["states"] >= 30
    assert "highway-135m-mix.gguf" in report["identity"]
    template = PromptTemplate.load("adapter-lookahead-conservative")
    options = llm_options("llama", template.name, {"adapter": "highway-135m-mix.gguf"})
    backend = backend_from_name("llama", style=template.style, **options)
    identity = student_identity(backend, template, "one")
    assert report["identity"] == identity and report["file"] == shipped_name(identity)
    student = RewardStudent.load(out / report["file"], identity)
    assert student.n_features == LAYOUTS[2]


def test_fit_students_drivers_act_with_each_envs_own_actions():
    """``scripts/fit_student.py``'s episodes step the intersection (three actions: SLOWER, IDLE,
    FASTER at 0-2) by its own indices: with the five-action index, FASTER (3) and SLOWER (4)
    are no actions of it and highway-env raises in its first episode. Every driver's episode
    runs and each state offers only the env's actions."""
    fit = load_script("fit_student")
    template = PromptTemplate.load("adapter-lookahead-conservative")
    got = list(fit.episodes(90, 3, ["intersection-v0"], template))
    assert len(got) == 90
    assert len({ep for ep, _, _ in got}) >= 3  # the random, rules and faster drivers' episodes
    for _, scene, last in got:
        assert set(scene.available_actions) <= {"SLOWER", "IDLE", "FASTER"}
        assert last in {"SLOWER", "IDLE", "FASTER"}
    assert {last for _, _, last in got} >= {"SLOWER", "FASTER"}
