"""The two state machines: a robot's control mode (agents.modes) and a robot's fault state
(world.faults.RobotState). Each is a table of allowed transitions walked here in full:
every allowed pair gives its target, every other pair raises and changes nothing."""

from __future__ import annotations

import itertools
from typing import Any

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
from world.faults import (
    STATE_TRANSITIONS,
    Arrive,
    Crash,
    Drop,
    FaultPlan,
    FaultRunner,
    IllegalStateTransitionError,
    LinkModel,
    Noise,
    Pause,
    Restart,
    RobotState,
    StateEvent,
    can_apply,
    next_state,
)
from world.world import World, WorldConfig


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


# -- fault states ----------------------------------------------------------------------------
def test_every_fault_state_pair_is_allowed_by_the_table_or_raises() -> None:
    for state, event in itertools.product(RobotState, StateEvent):
        want = STATE_TRANSITIONS.get((state, event))
        assert can_apply(state, event) is (want is not None)
        if want is None:
            with pytest.raises(IllegalStateTransitionError):
                next_state(state, event)
        else:
            assert next_state(state, event) is want


def test_fault_state_table() -> None:
    R, E = RobotState, StateEvent
    assert STATE_TRANSITIONS == {
        (R.RUNNING, E.CRASH): R.CRASHED, (R.PAUSED, E.CRASH): R.CRASHED,
        (R.RUNNING, E.PAUSE): R.PAUSED, (R.PAUSED, E.RESUME): R.RUNNING,
        (R.CRASHED, E.RESTART): R.RUNNING, (R.ABSENT, E.ARRIVE): R.RUNNING}
    assert [str(s) for s in R] == ["running", "paused", "crashed", "absent"]  # summary names


class _SpyWorld(World):
    """A World that logs every call of the fault interface."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        self.calls: list[str] = []
        super().__init__(*args, **kw)

    def set_present(self, i: int, present: bool) -> None:
        self.calls.append(f"present {i} {present}")
        super().set_present(i, present)

    def set_sensor_noise(self, range_m: float, bearing_rad: float) -> None:
        self.calls.append(f"noise {range_m} {bearing_rad}")
        super().set_sensor_noise(range_m, bearing_rad)

    def install_links(self, links: LinkModel) -> None:
        self.calls.append("links")
        super().install_links(links)

    def place(self, i: int, x: float, y: float, theta: float) -> None:
        self.calls.append(f"place {i}")
        super().place(i, x, y, theta)


def test_the_runner_changes_the_world_only_through_its_interface() -> None:
    plan = FaultPlan((Drop(0, 0.1), Noise(2, 0.02, 0.01, until=4), Arrive(3, (5,)),
                      Crash(5, (2,), remove=True), Pause(6, (1,), until=8),
                      Crash(7, (1,)), Restart(9, (1,)))).check(6, 20)
    w = _SpyWorld(WorldConfig(n_robots=6), 3, plan.late_ids())
    runner = FaultRunner(plan, w, 3)
    states = []
    for k in range(10):
        runner.begin_tick(k)
        states.append({i: str(s) for i, s in runner.state.items() if s is not RobotState.RUNNING})
        w.apply({i: {"cmd": [0.1, 0.0], "bc": {"role": "follower"}} for i in runner.stepped})
    assert w.calls == ["present 5 False", "links", "noise 0.02 0.01", "place 5",
                       "noise 0.0 0.0", "present 2 False"]
    assert w.links is runner.links and w.present.tolist() == [True] * 2 + [False] + [True] * 3
    assert states[0] == {5: "absent"} and states[3] == {}
    assert states[6] == {1: "paused", 2: "crashed"} and states[7] == {1: "crashed", 2: "crashed"}
    assert states[8] == states[7]  # the pause's end finds robot 1 crashed: nothing to resume
    assert states[9] == {2: "crashed"}  # restarted; robot 2's body was removed
