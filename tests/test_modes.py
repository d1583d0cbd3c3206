"""Mode enumeration (Equation 1) and the gamepad state machine."""

from __future__ import annotations

import re
from itertools import product
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.controllers.modes import (
    GROUP_NAMES,
    Mode,
    ModeEvent,
    count_modes,
    enumerate_modes,
    get_mode,
    mode_groups,
    next_mode,
)
from coopmanip.errors import ModeError, UnknownNameError
from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig

DOCS = Path(__file__).resolve().parents[1] / "docs" / "modes.md"


def _scene(mobile: list[bool]) -> SceneConfig:
    robots = tuple(
        RobotConfig(f"r{i + 1}", "a1" if mob else "pedestal", "coop6", pos=(float(i), 0.0))
        for i, mob in enumerate(mobile)
    )
    obj = ObjectConfig() if len(robots) <= 2 else ObjectConfig(shape="disc", length=0.5)
    return SceneConfig(robots, object=obj)


def _brute_force_count(n: int, m: int) -> int:
    """Count modes by listing subsets as bit vectors, independently of Equation (1)."""
    cooperative = sum(1 for bits in product((0, 1), repeat=n) if sum(bits) >= 2)
    base_moves = sum(1 for bits in product((0, 1), repeat=m) if sum(bits) >= 1)
    individual = n + m
    return cooperative + 2 * base_moves + individual


# ---------------------------------------------------------------- Equation (1)


def test_count_modes_matches_the_papers_worked_examples():
    assert count_modes(2, 0) == 3
    assert count_modes(2, 1) == 6
    assert count_modes(2, 2) == 11


@pytest.mark.parametrize("n", range(2, 9))
def test_count_modes_matches_brute_force_subsets(n):
    for m in range(n + 1):
        assert count_modes(n, m) == _brute_force_count(n, m), (n, m)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((1, 0), "n_manipulators"),
        ((0, 0), "n_manipulators"),
        ((-3, 0), "n_manipulators"),
        ((2, 3), "n_mobile_bases"),
        ((2, -1), "n_mobile_bases"),
        ((2.0, 1), "n_manipulators"),
        ((True, 0), "n_manipulators"),
        ((3, "1"), "n_mobile_bases"),
        ((3, None), "n_mobile_bases"),
    ],
)
def test_count_modes_rejects_bad_arguments_by_name(args, field):
    with pytest.raises(ModeError, match=field):
        count_modes(*args)


# ---------------------------------------------------------------- enumeration


def test_paper_real_has_table_1s_eleven_modes_in_six_groups_in_the_papers_order():
    modes = enumerate_modes("paper-real")
    assert len(modes) == 11
    assert mode_groups(modes) == (1, 2, 3, 4, 5, 6)
    assert [m.label for m in modes] == [
        "1 base r1",
        "1 base r2",
        "1 arm r1",
        "1 arm r2",
        "2 base r1 about fixed object",
        "2 base r2 about fixed object",
        "3 base r1 with object",
        "3 base r2 with object",
        "4 bimanual r1+r2",
        "5 bases r1+r2 with object",
        "6 bases r1+r2 about fixed object",
    ]
    by_group = {g: [m for m in modes if m.group == g] for g in range(1, 7)}
    assert [len(by_group[g]) for g in range(1, 7)] == [4, 2, 2, 1, 1, 1]
    # Table 1's "systems controlled" and object column
    for m in by_group[1]:
        assert len(m.bases) + len(m.arms) == 1 and m.object == "none"
    for m in by_group[2]:
        assert m.bases == m.arms and len(m.bases) == 1 and m.object == "fixed"
    for m in by_group[3]:
        assert m.bases == m.arms and len(m.bases) == 1 and m.object == "coupled"
    assert by_group[4][0].bases == () and by_group[4][0].arms == ("r1", "r2")
    assert by_group[4][0].object == "driven"
    assert by_group[5][0].bases == ("r1", "r2") and by_group[5][0].object == "coupled"
    assert by_group[6][0].bases == ("r1", "r2") and by_group[6][0].object == "fixed"
    assert by_group[5][0].leader == "r1" and by_group[5][0].followers == ("r2",)


@pytest.mark.parametrize(
    ("preset", "n", "m", "groups"),
    [
        ("paper-real", 2, 2, (1, 2, 3, 4, 5, 6)),
        ("paper-sim", 2, 2, (1, 2, 3, 4, 5, 6)),
        ("fixed-pair", 2, 0, (1, 4)),
        ("fixed-mobile", 2, 1, (1, 2, 3, 4)),
        ("trio", 3, 3, (1, 2, 3, 4, 5, 6)),
    ],
)
def test_every_preset_has_equation_1s_count(preset, n, m, groups):
    modes = enumerate_modes(preset)
    assert len(modes) == count_modes(n, m)
    assert mode_groups(modes) == groups


@settings(max_examples=150, deadline=None)
@given(st.lists(st.booleans(), min_size=2, max_size=6))
def test_enumeration_lists_every_subset_once_for_any_team(mobile):
    scene = _scene(mobile)
    names = [r.name for r in scene.robots]
    bases = [r.name for r in scene.robots if r.mobile]
    modes = enumerate_modes(scene)
    n, m = len(names), len(bases)
    assert len(modes) == count_modes(n, m) == _brute_force_count(n, m)
    assert [md.id for md in modes] == list(range(len(modes)))
    assert len({md.label for md in modes}) == len(modes)
    # groups appear in ascending blocks, so cycling is well defined
    gs = [md.group for md in modes]
    assert gs == sorted(gs)
    key = {(md.group, md.bases, md.arms) for md in modes}
    assert len(key) == len(modes)

    def subsets(items, lo):
        return {
            tuple(x for x, b in zip(items, bits, strict=True) if b)
            for bits in product((0, 1), repeat=len(items))
            if sum(bits) >= lo
        }

    assert {md.arms for md in modes if md.group == 4} == subsets(names, 2)
    assert {md.bases for md in modes if md.group == 5} == subsets(bases, 2)
    assert {md.bases for md in modes if md.group == 6} == subsets(bases, 2)
    assert {md.bases for md in modes if md.group in (2, 3)} == subsets(bases, 1) - subsets(
        bases, 2
    )
    g1 = [md for md in modes if md.group == 1]
    assert [md.bases[0] for md in g1 if md.bases] == bases  # bases first, robot order
    assert [md.arms[0] for md in g1 if md.arms] == names
    assert g1[: len(bases)] == [md for md in g1 if md.bases]
    for md in modes:
        assert set(md.robots) <= set(names)
        assert set(md.bases) <= set(bases)  # a fixed pedestal is never driven
        assert md.needs_grasp == (() if md.group == 1 else md.arms)
        assert md.label.startswith(f"{md.group} ")


def test_enumerate_modes_errors():
    with pytest.raises(ModeError, match="at least 2"):
        enumerate_modes(SceneConfig((RobotConfig("solo"),)))
    with pytest.raises(UnknownNameError, match="paper-real"):
        enumerate_modes("no-such-preset")
    with pytest.raises(ModeError, match="SceneConfig"):
        enumerate_modes(42)  # type: ignore[arg-type]


def test_get_mode_by_id_and_label_and_errors():
    modes = enumerate_modes("paper-real")
    assert get_mode(modes, 8).label == "4 bimanual r1+r2"
    assert get_mode(modes, np.int64(8)) is modes[8]
    assert get_mode(modes, "1 arm r2") is modes[3]
    assert get_mode(modes, modes[5]) is modes[5]
    with pytest.raises(ModeError, match="0 to 10"):
        get_mode(modes, 11)
    with pytest.raises(ModeError, match="0 to 10"):
        get_mode(modes, -1)
    with pytest.raises(ModeError, match="int id or a label"):
        get_mode(modes, 2.0)  # type: ignore[arg-type]
    with pytest.raises(ModeError, match="int id or a label"):
        get_mode(modes, True)
    with pytest.raises(UnknownNameError, match="4 bimanual r1\\+r2"):
        get_mode(modes, "4 bimanual r2+r1")
    trio = enumerate_modes("trio")
    with pytest.raises(ModeError, match="not a mode of this scene"):
        get_mode(modes, trio[20])


# ---------------------------------------------------------------- state machine


def test_virtual_gamepad_cycles_all_paper_real_modes_in_order():
    modes = enumerate_modes("paper-real")
    events = [ModeEvent.NEXT_TARGET] * 3 + [ModeEvent.NEXT_GROUP, ModeEvent.NEXT_TARGET,
                                            ModeEvent.NEXT_GROUP, ModeEvent.NEXT_TARGET,
                                            ModeEvent.NEXT_GROUP, ModeEvent.NEXT_GROUP,
                                            ModeEvent.NEXT_GROUP]
    mode = modes[0]
    visited = [mode.id]
    for ev in events:
        mode = next_mode(modes, mode, ev)
        visited.append(mode.id)
    assert visited == list(range(11))
    # one more group press wraps to the first group, first target
    assert next_mode(modes, mode, "next_group") is modes[0]
    # the single trigger (paper) walks the ids and wraps
    assert next_mode(modes, 10, ModeEvent.NEXT) is modes[0]
    assert next_mode(modes, 3, ModeEvent.NEXT) is modes[4]
    # target cycling wraps inside its group
    assert next_mode(modes, 3, ModeEvent.NEXT_TARGET) is modes[0]
    assert next_mode(modes, 0, ModeEvent.PREV_TARGET) is modes[3]
    assert next_mode(modes, 8, ModeEvent.NEXT_TARGET) is modes[8]
    assert next_mode(modes, 0, ModeEvent.PREV_GROUP) is modes[10]


@pytest.mark.parametrize(
    ("preset", "groups"),
    [("fixed-pair", (1, 4)), ("fixed-mobile", (1, 2, 3, 4)), ("trio", (1, 2, 3, 4, 5, 6))],
)
def test_group_cycling_skips_groups_without_targets(preset, groups):
    modes = enumerate_modes(preset)
    mode = modes[0]
    seen = [mode.group]
    for _ in range(len(groups)):
        mode = next_mode(modes, mode, ModeEvent.NEXT_GROUP)
        seen.append(mode.group)
    assert tuple(seen) == (*groups, groups[0])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.booleans(), min_size=2, max_size=5),
    st.data(),
)
def test_state_machine_properties(mobile, data):
    modes = enumerate_modes(_scene(mobile))
    groups = mode_groups(modes)
    start = data.draw(st.integers(0, len(modes) - 1))
    mode = modes[start]
    events = data.draw(st.lists(st.sampled_from(list(ModeEvent)), max_size=30))
    for ev in events:
        new = next_mode(modes, mode, ev)
        assert isinstance(new, Mode) and modes[new.id] is new
        if ev in (ModeEvent.NEXT_TARGET, ModeEvent.PREV_TARGET):
            assert new.group == mode.group
            back = ModeEvent.PREV_TARGET if ev is ModeEvent.NEXT_TARGET else ModeEvent.NEXT_TARGET
            assert next_mode(modes, new, back) is mode
        elif ev in (ModeEvent.NEXT_GROUP, ModeEvent.PREV_GROUP):
            step = 1 if ev is ModeEvent.NEXT_GROUP else -1
            assert new.group == groups[(groups.index(mode.group) + step) % len(groups)]
            assert new is next(m for m in modes if m.group == new.group)
        else:
            assert new.id == (mode.id + 1) % len(modes)
        mode = new
    # pressing the target button as often as the group has targets returns to the start
    n_targets = sum(1 for m in modes if m.group == mode.group)
    cur = mode
    for _ in range(n_targets):
        cur = next_mode(modes, cur, ModeEvent.NEXT_TARGET)
    assert cur is mode
    # every mode is reachable by group presses then target presses
    for target in modes:
        cur = modes[0]
        while cur.group != target.group:
            cur = next_mode(modes, cur, ModeEvent.NEXT_GROUP)
        while cur is not target:
            cur = next_mode(modes, cur, ModeEvent.NEXT_TARGET)


def test_state_machine_errors():
    modes = enumerate_modes("paper-real")
    with pytest.raises(ModeError, match="next_group"):
        next_mode(modes, 0, "jump")
    with pytest.raises(ModeError, match="0 to 10"):
        next_mode(modes, 12, ModeEvent.NEXT)
    with pytest.raises(ModeError, match="empty"):
        next_mode((), 0, ModeEvent.NEXT)


# ---------------------------------------------------------------- docs


def test_docs_mode_table_matches_paper_real():
    text = DOCS.read_text()
    rows = re.findall(r"^\|\s*(\d+)\s*\|\s*(\d)\s*\|\s*`([^`]+)`\s*\|", text, flags=re.M)
    modes = enumerate_modes("paper-real")
    assert [(int(i), int(g), lab) for i, g, lab in rows] == [
        (m.id, m.group, m.label) for m in modes
    ]
    for g, name in GROUP_NAMES.items():
        assert name in text, (g, name)
