"""The fine-tune's example cap: the rare targets are all kept, the common ones cut to the cap."""

from __future__ import annotations

import os
from collections import Counter

import pytest

from offline_llmrl.finetune.data import Example, FinetuneError, cap_examples


def _examples() -> list[Example]:
    out = []
    for variant, counts in (("student-default", {"IDLE": 40, "SLOWER": 12, "LANE_LEFT": 3}),
                            ("student-aggressive", {"FASTER": 25, "LANE_RIGHT": 2})):
        for action, n in counts.items():
            out += [Example(f"{variant}/{action}/{i}", action + '"}', variant, action)
                    for i in range(n)]
    return out


def test_the_cap_cuts_each_style_and_target_on_its_own_and_keeps_the_rare_ones():
    capped = cap_examples(_examples(), 10, seed=1)
    counts = Counter((e.variant, e.action) for e in capped)
    assert counts == {("student-default", "IDLE"): 10, ("student-default", "SLOWER"): 10,
                      ("student-default", "LANE_LEFT"): 3, ("student-aggressive", "FASTER"): 10,
                      ("student-aggressive", "LANE_RIGHT"): 2}
    # a seeded draw, in the original order
    assert capped == cap_examples(_examples(), 10, seed=1)
    assert cap_examples(_examples(), 10, seed=2) != capped
    order = [e.context for e in _examples()]
    assert [e.context for e in capped] == sorted((e.context for e in capped), key=order.index)


def test_a_cap_under_one_is_refused():
    with pytest.raises(FinetuneError, match="at least one"):
        cap_examples(_examples(), 0)


def test_bf16_autocast_only_where_the_cpu_multiplies_bf16(tmp_path):
    """bfloat16 autocast is many times slower on a CPU without AMX or AVX512-BF16 (a scalar
    kernel on one thread), so the default turns it on only where the flags show one."""
    from offline_llmrl.finetune.lora import TrainSettings, cpu_has_bf16

    for flags, has in (("fpu sse2 avx2 fma", False), ("avx2 avx512f avx512_bf16", True),
                       ("avx2 amx_tile amx_bf16", True)):
        info = tmp_path / "cpuinfo"
        info.write_text(f"processor\t: 0\nmodel name\t: x\nflags\t\t: {flags}\n\nprocessor\t: 1\n")
        assert cpu_has_bf16(str(info)) is has
    assert cpu_has_bf16(str(tmp_path / "missing")) is False
    assert TrainSettings(bf16=False).bf16 is False and TrainSettings(bf16=True).bf16 is True
    assert TrainSettings().bf16 is cpu_has_bf16()


def test_threads_follow_the_environment_where_none_are_given(monkeypatch):
    """A fine-tune or its check given no thread count takes ``OFFLINE_LLMRL_THREADS`` (one per
    test worker), not a fixed two that oversubscribes the cores under ``pytest -n``."""
    from offline_llmrl.finetune.lora import TrainSettings

    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "3")
    assert TrainSettings().threads == 3
    assert TrainSettings(threads=5).threads == 5
    monkeypatch.delenv("OFFLINE_LLMRL_THREADS")
    assert TrainSettings().threads == min(2, os.cpu_count() or 1)


MIX = ["highway-fast-v0", "merge-v0", "intersection-v0"]


def test_a_mix_of_envs_shares_the_states_out_and_tags_each_with_its_env():
    """``finetune --envs``: every env gets its share (the first ones the remainder), each state
    is one of its env (intersection-v0 acts with SLOWER, IDLE and FASTER only, and its scene
    has a route), and the draw is seeded."""
    from offline_llmrl.finetune.data import collect_mixed_states

    tagged = collect_mixed_states(8, MIX, seed=2)
    assert Counter(e for e, _ in tagged) == {"highway-fast-v0": 3, "merge-v0": 3,
                                             "intersection-v0": 2}
    for env_id, scene in tagged:
        if env_id == "intersection-v0":
            assert set(scene.available_actions) <= {"SLOWER", "IDLE", "FASTER"}
            assert scene.route is not None and scene.route.junction == "intersection"
        else:
            assert scene.route is None
    assert [s.to_dict() for _, s in tagged] == [
        s.to_dict() for _, s in collect_mixed_states(8, MIX, seed=2)]
    with pytest.raises(FinetuneError, match="at least one env"):
        collect_mixed_states(8, [])


@pytest.mark.parametrize("args, words", [
    (["--envs", "racetrack-v0"], "racetrack-v0 is not a discrete-action highway-env env"),
    (["--envs", "merge-v0", "--task", "judge"], "only --task decide samples states"),
    (["--envs", ",".join(MIX), "--states", "2"], "3 envs need at least as many states"),
])
def test_a_bad_env_mix_is_refused_before_any_work(args, words, tmp_path, capsys):
    from conftest import cli

    out = tmp_path / "adapter"
    assert cli("finetune", *args, "--out", out, "--report", tmp_path / "r.json") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --envs: ") and "\n" not in err and words in err, err
    assert not list(tmp_path.iterdir())  # nothing written
