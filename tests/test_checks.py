"""Values refused before they train on nonsense, and what a reward student's identity holds:
learning_starts past the run, a policy frequency above the simulation's, the student's prompt
style and last-action line, and the model file by its content."""

from __future__ import annotations

import os
import shutil
from dataclasses import replace

import gymnasium as gym
import pytest

from offline_llmrl import models
from offline_llmrl.env import EnvError, make_raw_env
from offline_llmrl.hyperparams import HyperparamError, check_frequencies, check_learning_starts
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards.amortized import student_identity
from offline_llmrl.rewards.student import RewardStudent, shipped_name, shipped_student


def test_learning_starts_at_or_above_the_timesteps_is_refused():
    check_learning_starts({"learning_starts": 199}, 200)
    check_learning_starts({"gamma": 0.9}, 10)  # PPO: no learning_starts
    for starts, steps in ((200, 200), (1000, 120)):
        with pytest.raises(HyperparamError, match=f"learning_starts={starts} is not below "
                           f"--timesteps {steps}: the agent would never learn"):
            check_learning_starts({"learning_starts": starts}, steps)


def test_a_policy_frequency_above_the_simulation_frequency_is_refused():
    check_frequencies("highway-fast-v0", {})
    check_frequencies("highway-v0", {"policy_frequency": 15, "simulation_frequency": 15})
    with pytest.raises(EnvError, match="policy_frequency=10 is above simulation_frequency=5"):
        check_frequencies("highway-fast-v0", {"policy_frequency": 10})  # its default sim: 5
    with pytest.raises(EnvError, match="policy_frequency=20 is above simulation_frequency=15"):
        check_frequencies("highway-v0", {"policy_frequency": 20})
    # what the check prevents (make_raw_env refuses it too): highway-env itself simulates no
    # frame a step, and nothing moves
    with pytest.raises(EnvError, match="policy_frequency=10 is above"):
        make_raw_env("highway-fast-v0", {"policy_frequency": 10, "duration": 3})
    env = gym.make("highway-fast-v0", config={"policy_frequency": 10, "duration": 3})
    env.reset(seed=0)
    x = float(env.unwrapped.vehicle.position[0])
    env.step(3)
    assert float(env.unwrapped.vehicle.position[0]) == x
    env.close()


class _Backend:
    name = "llama"

    def __init__(self, model_id: str) -> None:
        self.model_id = model_id


def test_the_student_identity_holds_the_prompts_style_and_last_action_line():
    base = PromptTemplate.load("adapter-default")
    b = _Backend("m:abc")
    ident = student_identity(b, base, "one")
    other_style = replace(base, style="conservative")
    other_last = replace(base, parts={**base.parts, "last_action": "Before: {last_action}."})
    assert student_identity(b, other_style, "one") != ident
    assert student_identity(b, other_last, "one") != ident
    assert other_last.fixed_prefix("one") == base.fixed_prefix("one")  # the old identity's text
    assert student_identity(_Backend("m:abd"), base, "one") != ident


def test_a_model_file_is_named_by_its_content(tmp_path):
    """A file re-exported under the same name and size is another model (another decision
    cache, another reward student); the hash is read once per (path, size, mtime)."""
    from offline_llmrl.backends.llama import model_identity

    f = tmp_path / "model.gguf"
    f.write_bytes(b"a" * 1000)
    first = model_identity(f)
    assert first.startswith("model.gguf:") and first == model_identity(f)
    st = f.stat()
    f.write_bytes(b"b" * 1000)  # same name, same size
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10_000_000))
    assert model_identity(f) != first
    calls = []
    real = models.sha256_file
    try:
        models.sha256_file = lambda p: calls.append(p) or real(p)
        models.file_digest(f)
        models.file_digest(f)
    finally:
        models.sha256_file = real
    assert calls == []  # cached: not read again
    lora = tmp_path / "adapter.gguf"
    lora.write_bytes(b"x" * 10)
    assert model_identity(f, lora, True).endswith(f"+adapter.gguf:{models.file_digest(lora)[:12]}"
                                                  "+merged")
    folder = tmp_path / "hf"
    folder.mkdir()
    (folder / "w.safetensors").write_bytes(b"1")
    one = models.file_digest(folder)
    shutil.copy(folder / "w.safetensors", folder / "config.json")
    assert models.file_digest(folder) != one


@pytest.mark.parametrize("adapter_file,prompt", [
    (models.ADAPTER_FILE, models.DEFAULT_PROMPT), (models.ADAPTER_FILE, "adapter-lookahead-default"),
    (models.RULES_ADAPTER_FILE, "adapter-default"),
    # their names before the rename, read until the next release: the same students
    (models.ADAPTER_FILE, "student-lookahead-conservative"),
    (models.RULES_ADAPTER_FILE, "student-default")])
def test_the_bundled_model_finds_its_shipped_student(adapter_file, prompt):
    """The bundled model (by its content: the sha256 its wheel is checked by) with each shipped
    decision adapter merged, under the prompt that adapter learned (the one a run picks it for):
    the pre-fit student in models/students/ is found and loads."""
    from offline_llmrl.backends.llama import model_identity

    path, adapter = models.default_model_path(), models.default_adapter_path(adapter_file)
    if adapter is None:
        pytest.skip("no shipped adapter")
    assert models.adapter_file_for(prompt) == adapter_file
    if path.exists():
        assert models.file_digest(path) == models.SMOLLM2.sha256
        model_id = model_identity(path, adapter, merged=True)
    else:  # not fetched: the content is the one its wheel is checked by
        model_id = (f"{models.SMOLLM2.file}:{models.SMOLLM2.sha256[:12]}+{adapter.name}:"
                    f"{models.sha256_file(adapter)[:12]}+merged")
    ident = student_identity(_Backend(model_id), PromptTemplate.load(prompt), "one")
    found = shipped_student(ident)
    assert found is not None and found.name == shipped_name(ident), ident
    assert RewardStudent.load(found, ident).labels > 1000
    # a run that asks for it starts from it, and its summary says so (as does a run folder's
    # config.yml written before fresh was the default: student null, and one that names no
    # student: shipped is the default again); fresh starts untrained
    from offline_llmrl.build import build_labeller
    from offline_llmrl.config import TrainConfig

    shipped = f"shipped {found.name}"
    for llm, origin in (({"student": "shipped"}, shipped), ({"student": None}, shipped),
                        ({}, shipped), ({"student": "fresh"}, "fresh")):
        cfg = TrainConfig.from_dict({"reward": {"name": "combined"}, "llm": {
            "backend": "llama", "prompt": prompt, **llm}})
        labeller = build_labeller(cfg, _Backend(model_id))
        try:
            assert labeller.summary()["started_from"] == origin
            assert (labeller.student.labels > 1000) == (origin == shipped)
        finally:
            labeller.close()
