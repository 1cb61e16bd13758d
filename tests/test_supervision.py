"""The launcher's child state machine and its phases (launcher/supervision.py), walked the
way h11 tests its state table: every allowed transition, and every other pair refused with
nothing changed."""

from __future__ import annotations

import itertools

import pytest

from launcher.supervision import (
    CHILD_TRANSITIONS,
    PHASES,
    ChildEvent,
    ChildMachine,
    ChildState,
    Phase,
    TransitionError,
    next_phase,
)


@pytest.mark.parametrize(("state", "event"), list(itertools.product(ChildState, ChildEvent)))
def test_every_pair_is_allowed_by_the_table_or_refused(state: ChildState,
                                                       event: ChildEvent) -> None:
    m = ChildMachine(state=state)
    want = CHILD_TRANSITIONS.get((state, event))
    if want is None:
        with pytest.raises(TransitionError):
            m.step(event)
        assert m.state is state and m.history == [] and m.exit_expected is None
    else:
        assert m.step(event) is want


def test_exits_are_expected_only_when_asked_for() -> None:
    stopped = ChildMachine()
    for e in (ChildEvent.STARTED, ChildEvent.STOP, ChildEvent.EXIT):
        stopped.step(e)
    assert stopped.exit_expected and stopped.stopped_by_us
    crashed = ChildMachine()
    for e in (ChildEvent.STARTED, ChildEvent.PAUSE, ChildEvent.CRASH, ChildEvent.STOP,
              ChildEvent.EXIT):
        crashed.step(e)
    assert crashed.exit_expected and crashed.crashed_by_plan
    died = ChildMachine()
    for e in (ChildEvent.STARTED, ChildEvent.PAUSE, ChildEvent.RESUME, ChildEvent.EXIT):
        died.step(e)
    assert died.exit_expected is False and not died.crashed_by_plan


def test_nothing_follows_an_exit() -> None:
    m = ChildMachine()
    m.step(ChildEvent.STARTED)
    m.step(ChildEvent.EXIT)
    for e in ChildEvent:
        with pytest.raises(TransitionError):
            m.step(e)
    assert m.state is ChildState.EXITED


@pytest.mark.parametrize(("now", "want"), list(itertools.product(Phase, Phase)))
def test_supervisor_phases(now: Phase, want: Phase) -> None:
    if want in PHASES[now]:
        assert next_phase(now, want) is want
    else:
        with pytest.raises(TransitionError):
            next_phase(now, want)
