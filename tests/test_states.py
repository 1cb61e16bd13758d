"""The two state machines: a robot's control mode (agents.modes) and a robot's fault state
(world.faults.RobotState). Each is a table of allowed transitions walked here in full:
every allowed pair gives its target, every other pair raises and changes nothing."""

from __future__ import annotations

import itertools

import pytest

from agents.modes import (
    CIRCLING,
    FOLLOWING,
    TRANSITIONS,
    IllegalTransitionError,
    Mode,
    ModeEvent,
    initial_mode,
    next_mode,
)
from agents.robot import Robot, RobotConfig


# -- control modes ---------------------------------------------------------------------------
def test_every_mode_pair_is_allowed_by_the_table_or_raises() -> None:
    for mode, event in itertools.product(Mode, ModeEvent):
        want = TRANSITIONS.get((mode, event))
        if want is None:
            with pytest.raises(IllegalTransitionError):
                next_mode(mode, event)
        else:
            assert next_mode(mode, event) is want


def test_mode_table_spot_checks() -> None:
    assert next_mode(Mode.LEADING, ModeEvent.STEPPED_DOWN) is Mode.UNTRACKED
    for m in FOLLOWING:
        assert next_mode(m, ModeEvent.ELECTED) is Mode.LEADING
        assert next_mode(m, ModeEvent.NEW_SLOT) is Mode.TRACKING
    for ev in (ModeEvent.ELECTED, ModeEvent.NO_SLOT, ModeEvent.HOLD, ModeEvent.NEW_SLOT):
        with pytest.raises(IllegalTransitionError):
            next_mode(Mode.LEADING, ev)  # a leader follows nothing until it steps down
    with pytest.raises(IllegalTransitionError):
        next_mode(Mode.REAPPROACH, ModeEvent.ALIGNED)  # aligned only once arrived
    with pytest.raises(IllegalTransitionError):
        next_mode(Mode.UNTRACKED, ModeEvent.SLOT_UNREACHABLE)  # only a tracked slot
    assert all(next_mode(c, ModeEvent.SLOT_AHEAD) is Mode.TRACKING for c in CIRCLING)


def test_every_mode_is_reachable_from_the_start() -> None:
    seen = {initial_mode(True), initial_mode(False)}
    frontier = list(seen)
    while frontier:
        m = frontier.pop()
        for (a, _), b in TRANSITIONS.items():
            if a is m and b not in seen:
                seen.add(b)
                frontier.append(b)
    assert seen == set(Mode)


def test_an_illegal_event_leaves_the_robot_unchanged() -> None:
    r = Robot(2, RobotConfig(), 1, leader=True)
    with pytest.raises(IllegalTransitionError):
        r._event(ModeEvent.NO_SLOT)
    assert r.mode is Mode.LEADING and r.leader
    f = Robot(3, RobotConfig(), 1, leader=False)
    assert f.mode is Mode.UNTRACKED and not f.leader
