"""The deterministic ``rules`` backend: invariants on real states, and its choices by hand."""

from __future__ import annotations

import pytest

from offline_llmrl.backends import BACKENDS, BackendError, backend_from_name
from offline_llmrl.backends.rules import STYLES, RulesBackend, rank
from offline_llmrl.decision import parse_answer
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import assess, safe_actions


def _decide(scene, mode="one", style="default"):
    request = PromptTemplate.load("default").render(scene, None, mode)
    return RulesBackend(style).decide(request)


@pytest.mark.parametrize("style", ["default", "conservative", "aggressive"])
def test_invariants_on_real_states(env_scenes, style):
    """Best is available and safe whenever a safe action exists; same scene, same answer."""
    h = STYLES[style]
    backend = RulesBackend(style)
    template = PromptTemplate.load("default")
    some_unsafe = 0
    for scene in env_scenes:
        safe = safe_actions(scene, assess(scene.ego, scene.lanes, h))
        some_unsafe += not all(safe.values())
        order = rank(scene, h)
        assert sorted(order) == sorted(scene.available_actions)
        n_safe = sum(safe.values())
        assert all(safe[a] for a in order[:n_safe]), order
        one = backend.decide(template.render(scene, None, "one"))
        two = backend.decide(template.render(scene, "FASTER", "two"))
        assert one.best == two.best == order[0]
        assert one.best in scene.available_actions
        if any(safe.values()):
            assert safe[one.best], (one.best, safe)
        assert one.second is None
        assert two.second in scene.available_actions
        if len(scene.available_actions) > 1:
            assert two.second != two.best
        again = RulesBackend(style).decide(template.render(scene, None, "two"))
        assert (again.best, again.second) == (two.best, two.second)
        assert parse_answer(one.raw) == (one.best, None)
    assert len(env_scenes) >= 100
    assert some_unsafe > 0, "no state had an unsafe action: the invariant was not exercised"


def test_real_states_use_several_actions(env_scenes):
    """The sample is varied enough that the rules pick more than one action."""
    assert len({rank(s)[0] for s in env_scenes}) >= 3


FREE = {}
BLOCKED = {"ahead": (40.0, 22.0)}  # accelerate unsafe, keep speed safe at 25 m/s
TIGHT = {"ahead": (25.0, 20.0)}  # keep speed unsafe, decelerate safe at 25 m/s
CAR_100 = {"ahead": (100.0, 25.0)}  # a safe lane, less free than an empty one
CUT_IN = {"behind": (6.0, 30.0)}  # lane change unsafe


@pytest.mark.parametrize(("case", "kw", "best"), [
    ("free road", dict(n_lanes=3, ego_lane=1), "FASTER"),
    ("free road at top speed", dict(n_lanes=3, ego_lane=1, speed=30.0), "IDLE"),
    ("far lead", dict(n_lanes=1, vehicles={0: CAR_100}), "FASTER"),
    ("blocked, left empty", dict(n_lanes=3, ego_lane=1, vehicles={1: BLOCKED, 2: CAR_100}),
     "LANE_LEFT"),
    ("blocked, right empty", dict(n_lanes=3, ego_lane=1, vehicles={1: BLOCKED, 0: CAR_100}),
     "LANE_RIGHT"),
    ("blocked, left unsafe", dict(n_lanes=3, ego_lane=1,
                                  vehicles={1: BLOCKED, 0: CUT_IN, 2: CAR_100}), "LANE_RIGHT"),
    ("blocked, no freer lane", dict(n_lanes=2, ego_lane=0,
                                    vehicles={0: BLOCKED, 1: {"ahead": (30.0, 25.0)}}), "IDLE"),
    ("blocked, neighbour unsafe", dict(n_lanes=2, ego_lane=0, vehicles={0: BLOCKED, 1: CUT_IN}),
     "IDLE"),
    ("blocked, one lane", dict(n_lanes=1, vehicles={0: BLOCKED}), "IDLE"),
    ("tight, one lane", dict(n_lanes=1, vehicles={0: TIGHT}), "SLOWER"),
    ("tight, neighbour unsafe", dict(n_lanes=2, ego_lane=1, vehicles={1: TIGHT, 0: CUT_IN}),
     "SLOWER"),
    ("tight, freer lane", dict(n_lanes=2, ego_lane=1, vehicles={1: TIGHT}), "LANE_LEFT"),
])
def test_hand_built_choices(scene_factory, case, kw, best):
    """IDLE / FASTER / lane change / SLOWER as the prompt's careful driver would."""
    scene = scene_factory(**kw)
    assert _decide(scene).best == best, case


def test_two_answers_on_hand_built_scene(scene_factory):
    """Both lanes safe and freer: the freer one first, the other second."""
    scene = scene_factory(n_lanes=3, ego_lane=1, vehicles={1: BLOCKED, 2: CAR_100})
    d = _decide(scene, "two")
    assert (d.best, d.second) == ("LANE_LEFT", "LANE_RIGHT")


def test_single_action_repeats_best(scene_factory):
    scene = scene_factory(available=("IDLE",))
    d = _decide(scene, "two")
    assert (d.best, d.second) == ("IDLE", "IDLE")


def test_unsafe_only_when_nothing_is_safe(scene_factory):
    """All unsafe: still an available action, SLOWER first."""
    scene = scene_factory(n_lanes=1, vehicles={0: {"ahead": (6.0, 10.0)}})
    assert not any(safe_actions(scene).values())
    assert _decide(scene).best == "SLOWER"


def test_styles_differ(scene_factory):
    """A lead 35 m ahead at the same speed: default accelerates, conservative keeps speed."""
    scene = scene_factory(n_lanes=1, vehicles={0: {"ahead": (35.0, 25.0)}})
    assert _decide(scene, style="default").best == "FASTER"
    assert _decide(scene, style="conservative").best == "IDLE"
    assert _decide(scene, style="aggressive").best == "FASTER"


def test_unknown_style_falls_back_to_default():
    assert RulesBackend("no-such-style").model_id == "rules-default"


def test_backend_from_name():
    b = backend_from_name("rules", style="conservative")
    assert (b.name, b.model_id) == ("rules", "rules-conservative")
    assert backend_from_name("none") is None
    with pytest.raises(BackendError) as e:
        backend_from_name("bogus")
    assert all(name in str(e.value) for name in BACKENDS)


@pytest.mark.parametrize(("name", "options", "message"), [
    ("rules", {"n_threads": 2}, "the rules backend takes no option 'n_threads' (it takes: no options)"),
    ("llama", {"base_url": "http://127.0.0.1:9/v1"},
     "the llama backend takes no option 'base_url' (it takes: model, n_threads, n_ctx"),
    ("openai", {"n_ctx": 512}, "the openai backend takes no option 'n_ctx' (it takes: model, base_url"),
    ("transformers", {"adapter": "x.gguf"}, "the transformers backend takes no option 'adapter'"),
    ("none", {"model": "m"}, "--backend none takes no backend options"),
])
def test_an_option_the_backend_does_not_take_is_an_error(name, options, message):
    """Nothing is dropped on the way: an option meant for another backend names the valid ones."""
    with pytest.raises(BackendError) as e:
        backend_from_name(name, **options)
    assert str(e.value).startswith(message)
