"""Prompt variants, the fixed-prefix layout, template errors and the scene text."""

from __future__ import annotations

import itertools

import pytest

from offline_llmrl import prompts
from offline_llmrl.actions import ACTION_TEXT
from offline_llmrl.paths import data_dir
from offline_llmrl.prompts import (
    PARTS,
    SCENE_FORMATS,
    PromptError,
    PromptTemplate,
    available_actions_text,
    describe,
    describe_compact,
    describe_lookahead,
    variants,
)

SHIPPED = ["aggressive", "conservative", "paper", "refined"]
HEADERS = ["Lane Information:", "Other Vehicles in all the Lanes:",
           "Safety Assessment for Lane Changes:", "Safety Assessment in Current Lane:"]


def test_variants_are_the_prompt_folders():
    # a folder under a renamed variant's old name (an older installation's) is not a variant
    folders = sorted(p.name for p in data_dir("prompts").iterdir() if p.is_dir())
    assert variants() == [f for f in folders if f != "proxy" and f not in prompts.RENAMED]
    assert set(SHIPPED) <= set(variants())


@pytest.mark.parametrize("name", variants())
def test_every_variant_loads(name):
    t = PromptTemplate.load(name)
    assert t.name == name
    assert set(t.parts) == set(PARTS)
    optional = getattr(prompts, "OPTIONAL_PARTS", set())
    assert all(t.parts[p] for p in PARTS if p not in optional)
    assert t.scene_format in SCENE_FORMATS


def test_variants_differ():
    """The paper-style variants differ in their rules text; every variant has its own prefix."""
    loaded = {n: PromptTemplate.load(n) for n in variants()}
    for a, b in itertools.combinations(SHIPPED, 2):
        assert loaded[a].parts["rules"] != loaded[b].parts["rules"], (a, b)
    for a, b in itertools.combinations(loaded, 2):
        assert loaded[a].fixed_prefix("one") != loaded[b].fixed_prefix("one"), (a, b)
    default = loaded["paper"]
    for name in SHIPPED:
        t = loaded[name]
        assert t.parts["system"] == default.parts["system"]
        assert t.parts["cautions"] == default.parts["cautions"]
        assert t.fixed_prefix("one").count(t.parts["rules"]) == 1


def _scene_text(t: PromptTemplate, scene) -> str:
    if t.scene_format == "lookahead":
        return describe_lookahead(scene, t.horizon)
    return describe(scene) if t.scene_format == "paper" else describe_compact(scene, t.headways)


@pytest.fixture
def two_scenes(scene_factory, env_scenes):
    hand = scene_factory(n_lanes=3, ego_lane=1, vehicles={1: {"ahead": (40.0, 22.0)}})
    return hand, env_scenes[5]


@pytest.mark.parametrize("mode", ["one", "two"])
@pytest.mark.parametrize("name", variants())
def test_fixed_prefix_then_scene(two_scenes, name, mode):
    """System message is the same whatever the scene; the scene is in the last (user) one."""
    t = PromptTemplate.load(name)
    reqs = [t.render(two_scenes[0], None, mode), t.render(two_scenes[1], "LANE_LEFT", mode)]
    systems = [r.messages[0] for r in reqs]
    assert systems[0] == systems[1] == {"role": "system", "content": t.fixed_prefix(mode)}
    for req, scene in zip(reqs, two_scenes, strict=True):
        assert [m["role"] for m in req.messages] == ["system", "user"]
        assert req.prefix_chars == len(req.messages[0]["content"])
        assert (req.mode, req.variant, req.scene) == (mode, name, scene)
        user = req.messages[-1]["content"]
        assert _scene_text(t, scene) in user
        tail = available_actions_text(scene) if t.scene_format == "paper" else _scene_text(t, scene)
        assert user.endswith(tail)
        assert _scene_text(t, scene) not in req.messages[0]["content"]
    assert reqs[0].messages[1] != reqs[1].messages[1]
    fmt = "decision1" if mode == "two" else '{"decision": '
    assert fmt in systems[0]["content"]


def test_last_action_is_filled(scene_factory):
    t = PromptTemplate.load("default")
    scene = scene_factory()
    user = t.render(scene, "FASTER").messages[1]["content"]
    assert f"'FASTER' ({ACTION_TEXT['FASTER']})" in user
    assert "{{" not in user
    first = t.render(scene, None).messages[1]["content"]
    assert f"'IDLE' ({ACTION_TEXT['IDLE']})" in first


def test_folder_variant_falls_back_to_default(tmp_path):
    (tmp_path / "rules.txt").write_text("Drive on the left.\n")
    t = PromptTemplate.load(tmp_path)
    default = PromptTemplate.load("default")
    assert t.name == tmp_path.name
    assert t.parts["rules"] == "Drive on the left."
    assert t.parts["system"] == default.parts["system"]


@pytest.mark.parametrize(("file", "text", "line"), [
    ("rules.txt", "Rule one.\nRule two.\nWatch {{scene}} here.\n", 3),
    ("rules.txt", "Rule one.\nUse {{last_action}} here.\n", 2),
    ("system.txt", "You drive.\nSee {{ last_action\n", 2),
    ("cautions.txt", "Careful.\nBe careful.\nStray }} brace.\n", 3),
    ("last_action.txt", "Last was {{last_action}}.\nIt meant {{nope}}.\n", 2),
    ("last_action.txt", "Last was {{last_action}} and {{last_action_text\n", 1),
    ("format_one.txt", "\n  \n", 1),
])
def test_broken_template_names_file_and_line(tmp_path, file, text, line):
    path = tmp_path / file
    path.write_text(text)
    with pytest.raises(PromptError) as e:
        PromptTemplate.load(tmp_path)
    assert str(e.value).startswith(f"{path}:{line}:")


def test_unknown_variant_lists_choices():
    with pytest.raises(PromptError) as e:
        PromptTemplate.load("no-such-variant")
    msg = str(e.value)
    assert "no-such-variant" in msg
    assert all(v in msg for v in variants())


def test_describe_text(scene_factory):
    """The paper's four sections with the scene's numbers."""
    scene = scene_factory(n_lanes=3, ego_lane=0, speed=24.0,
                          vehicles={0: {"ahead": (40.0, 22.0)},
                                    1: {"ahead": (12.34, 27.26), "behind": (8.0, 26.0)}})
    text = describe(scene)
    positions = [text.index(h) for h in HEADERS]
    assert positions == sorted(positions)
    assert "- Current Lane: lane_0" in text
    assert "- Left Adjacent Lane: None" in text
    assert "- Right Adjacent Lane: lane_1" in text
    assert "- Ego car is driving at 24.0m/s on lane_0" in text
    assert "veh1 is driving at 22.0m/s on lane_0, 40.0 m in front of ego car" in text
    assert "veh2 is driving at 27.3m/s on lane_1, 12.3 m in front of ego car" in text
    assert "veh3 is driving at 26.0m/s on lane_1, 8.0 m behind ego car" in text
    assert "- lane_2: There is no car driving on lane_2, this lane is safe" in text
    assert "- Left Lane Change: No such lane" in text
    assert "- Right Lane Change: Unsafe" in text
    assert "acceleration is unsafe with veh1" in text
    assert "keep lane with current speed is safe with veh1" in text


def test_available_actions_text(scene_factory):
    scene = scene_factory(n_lanes=2, ego_lane=1, speed=30.0)
    lines = available_actions_text(scene).splitlines()
    assert lines[2:] == [f"{a}--{ACTION_TEXT[a]};" for a in ("LANE_LEFT", "IDLE", "SLOWER")]
