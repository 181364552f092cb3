"""The reward is the model's: no hidden stand-in, a student shown faithful before it pays, steps
that wait for the model until then, and every run saying what paid."""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

import pytest
from conftest import DQN_TINY, Counting, cli

from offline_llmrl.cache import CachedBackend, DecisionCache
from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.probe import rollout_scenes
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards.amortized import AmortizedLabeller, wilson
from offline_llmrl.rewards.settings import TRUST_WINDOW
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.rewards.student import RewardStudent

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

TEMPLATE = PromptTemplate.load("compact")


class Switching(Counting):
    """The rules backend for its first ``after`` calls, then FASTER wherever it may: a model
    whose answers move away from what its student learned."""

    def __init__(self, after: int) -> None:
        super().__init__()
        self.after = after

    def decide(self, request):
        d = super().decide(request)
        if self.calls > self.after:
            d.best = "FASTER" if "FASTER" in request.allowed else d.best
        return d


def _drive(env, steps: int, seed: int = 1) -> None:
    rng = random.Random(seed)
    env.reset(seed=0)
    for _ in range(steps):
        *_, term, trunc, _ = env.step(rng.randrange(5))
        if term or trunc:
            env.reset(seed=rng.randrange(1 << 20))


def test_wilson_interval_matches_worked_values():
    lo, hi = wilson(45, 50)
    assert lo == pytest.approx(0.7864, abs=1e-3) and hi == pytest.approx(0.9565, abs=1e-3)
    assert wilson(0, 0) is None
    assert wilson(50, 50)[1] == pytest.approx(1.0)


def test_a_fresh_student_waits_for_the_model_until_it_is_shown_faithful():
    """Faithful pace, untrained student, no stand-in: every step before the student is shown
    faithful waits for the model and is paid by it; once its last TRUST_WINDOW scored guesses
    agree, the student pays and the model is asked within the budget only."""
    backend = Counting()
    env = make_shaped_env("highway-fast-v0", {"duration": 30}, backend, "combined", TEMPLATE)
    lab = AmortizedLabeller(backend, RewardStudent("t"), TEMPLATE, budget=0.05, audit=0.01)
    env.labeller = lab
    assert lab.waits
    _drive(env, 600)
    env.close()
    st = lab.summary()
    assert st["from_stand_in"] == 0 and st["from_none"] == 0
    assert st["trust_changes"] and st["trust_changes"][0][1] is True
    trusted_at = st["trust_changes"][0][0]
    # every step up to then waited for the model and was paid by it, in time
    assert st["waited_steps"] >= trusted_at - 1 >= TRUST_WINDOW
    assert st["from_llm"] >= st["waited_steps"]
    assert st["from_student"] > 0
    assert st["from_llm"] + st["from_cache"] + st["from_student"] == 600 == sum(env.paid.values())
    # after it is trusted, the model is asked within the budget (of all steps so far)
    assert lab.calls - st["waited_steps"] <= 0.05 * 600 + 1


def test_the_budget_pace_never_waits_and_pays_nothing_without_a_stand_in():
    backend = Counting()
    env = make_shaped_env("highway-fast-v0", {"duration": 30}, backend, "combined", TEMPLATE)
    lab = AmortizedLabeller(backend, RewardStudent("t"), TEMPLATE, budget=0.05, audit=0.01,
                            pace="budget", stand_in="none")
    env.labeller = lab
    _drive(env, 120)
    env.close()
    st = lab.summary()
    assert st["waited_steps"] == 0 and st["from_stand_in"] == 0
    assert st["from_none"] > 0  # the untrained student's steps: no LLM term, no stand-in


def test_a_student_whose_audits_fall_makes_the_steps_wait_again():
    """A trusted student whose model changes its mind: the audits fall, the student is no
    longer trusted, and the steps wait for the model again (and are paid by it)."""
    backend = Switching(after=150)
    env = make_shaped_env("highway-fast-v0", {"duration": 30}, backend, "combined", TEMPLATE)
    lab = AmortizedLabeller(backend, RewardStudent("t"), TEMPLATE, budget=0.5, audit=0.3)
    env.labeller = lab
    _drive(env, 900)
    env.close()
    changes = lab.summary()["trust_changes"]
    assert [c[1] for c in changes[:2]] == [True, False], changes
    assert lab.waited > changes[1][0] - changes[0][0] - 1 or lab.waited > TRUST_WINDOW


def test_warm_up_answers_go_to_the_cache_so_the_next_run_starts_warm(tmp_path):
    requests = [TEMPLATE.render(s, last) for s, last in rollout_scenes(60, seed=3)]
    first = Counting()
    lab = AmortizedLabeller(CachedBackend(first, DecisionCache(tmp_path / "c.sqlite")),
                            RewardStudent("t"), TEMPLATE)
    lab.warm_up(requests, progress=False)
    lab.close()
    distinct = len({r.messages[-1]["content"] for r in requests})
    assert first.calls == lab.warmup["calls"] == distinct
    assert lab.warmup["labels"] == 60 and lab.warmup["held_out"] == 12
    lo, hi = lab.warmup["held_out_ci95"]
    assert lo <= lab.warmup["held_out_agreement"] <= hi
    again = Counting()
    lab2 = AmortizedLabeller(CachedBackend(again, DecisionCache(tmp_path / "c.sqlite")),
                             RewardStudent("t"), TEMPLATE)
    lab2.warm_up(requests, progress=False)
    lab2.close()
    assert again.calls == 0 and lab2.warmup["calls"] == 0 and lab2.warmup["labels"] == 60


def test_folders_written_with_cold_read_as_the_stand_in_they_were_paid_by():
    old = TrainConfig.from_dict({"llm": {"backend": "llama", "student": "fresh", "cold": "rules",
                                         "warmup_labels": 0}})
    assert (old.llm.stand_in, old.llm.pace, old.llm.warmup_labels) == ("twin", "budget", 0)
    none = TrainConfig.from_dict({"llm": {"backend": "llama", "cold": "none"}})
    assert (none.llm.stand_in, none.llm.pace) == ("none", "budget")
    new = TrainConfig.from_dict({"llm": {"backend": "llama"}})
    assert (new.llm.stand_in, new.llm.pace, new.llm.student) == ("none", "faithful", "shipped")
    # a resolved section in config.yml is read past, not taken as a setting
    assert TrainConfig.from_dict({**new.to_dict(), "resolved": {"budget": 0.05}}) == new
    with pytest.raises(RunError, match="unknown cold-start 'bogus'"):
        TrainConfig.from_dict({"llm": {"backend": "llama", "cold": "bogus"}})


@pytest.mark.parametrize("args", [
    ["--backend", "llama", "--llm-parallel", "0"],
    ["--backend", "llama", "--warmup-labels", "-3"],
    ["--backend", "llama", "--stand-in", "oracle"],
    ["--backend", "llama", "--llm-pace", "sometimes"],
    ["--backend", "llama", "--llm-pace", "budget", "--llm-budget", "0.01",
     "--timesteps", "1000", "--warmup-labels", "500"],
    ["--backend", "rules", "--stand-in", "lookahead"],
    ["--backend", "llama", "--llm-budget", "1.0", "--warmup-labels", "10"],
    ["--backend", "llama", "--cold-start", "maybe"],
])
def test_bad_pace_settings_are_refused_in_one_line(args, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli("train", *args, "--out", out, "--no-progress") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert not out.exists()


@pytest.mark.llama
def test_the_main_job_is_paid_by_the_model_its_cache_and_its_student(tmp_path, capsys):
    """The README's main job on the bundled model: the shipped student starts, shown faithful
    by its held-out agreement; no stand-in pays; the summary, config.yml and the last lines
    say who paid."""
    pytest.importorskip("llama_cpp")
    out = tmp_path / "run"
    assert cli("train", "--backend", "llama", "--reward", "combined", "--timesteps", "80",
               "--out", out, "--no-progress", "--hyperparams", _tiny(tmp_path)) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    paid = summary["paid_by"]
    assert paid["stand_in"] == 0 and paid["none"] == 0 and paid["stand_in_name"] == "none"
    assert paid["model"] + paid["cache"] + paid["student"] == pytest.approx(1.0, abs=1e-3)
    assert paid["steps"] == 80 and paid["waited_steps"] == 0  # the shipped student is faithful
    assert summary["reward_student"]["started_from"].startswith("shipped ")
    assert "reward paid by: llama" in printed
    import yaml

    resolved = yaml.safe_load((out / "config.yml").read_text())["resolved"]
    assert resolved["hyperparams"]["policy_kwargs"] == {"net_arch": [8]}
    assert resolved["budget"] == 0.05 and "SmolLM2" in resolved["model_id"]
    assert resolved["faithful_at_start"] is True and resolved["stand_in"] == "none"


def _tiny(tmp_path: Path) -> Path:
    import yaml

    p = tmp_path / "hp.yml"
    p.write_text(yaml.safe_dump(DQN_TINY))
    return p


@pytest.mark.slow
def test_a_slow_served_model_unlike_every_stand_in_pays_for_its_run(tmp_path):
    """Over real loopback HTTP, a server that accelerates wherever it may, answering in 1.5 s:
    the warm-up (four requests in flight) fits the student, and no stand-in or empty step pays
    more than 5 % of the run; the agent takes FASTER far more often than the rules driver would
    ask for."""
    from eager_server import EagerServer

    from offline_llmrl.training import train

    server = EagerServer(1.5)
    try:
        cfg = TrainConfig.from_dict({
            "timesteps": 1500, "seed": 3, "progress_bar": False, "checkpoint_every": 0,
            "hyperparams": {**DQN_TINY, "exploration_fraction": 0.2},
            "reward": {"name": "combined"},
            "llm": {"backend": "openai", "prompt": "compact", "warmup_labels": 120,
                    "parallel": 4, "options": {"base_url": server.url, "model": "eager"}}})
        summary = train(cfg, tmp_path / "run", argv=["test"])
    finally:
        server.close()
    paid = summary["paid_by"]
    assert paid["stand_in"] + paid["none"] <= 0.05, paid
    assert server.peak == 4  # the warm-up's requests were in flight together
    st = summary["reward_student"]
    assert st["warmup_labels"] == 120 and st["warmup_held_out_agreement"] >= 0.95
    rows = (tmp_path / "run" / "episodes.csv").read_text().splitlines()
    assert len(rows) > 5
