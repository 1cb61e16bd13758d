"""The launcher's view of each child process, as a state machine fed by events (no I/O).

A child is STARTING until its process exists, then RUNNING. A planned pause makes it PAUSED
(SIGSTOP) until the planned resume; a planned crash (SIGKILL) makes it CRASHED; the
launcher's own stop (end of run, Ctrl-C) makes it STOPPING; its exit makes it EXITED. Any
other (state, event) pair is illegal: `step` raises and the child's state does not change,
the way h11 guards its protocol states. Whether an exit was expected follows from the state
it came from: after STOPPING or CRASHED it was asked for; a robot that leaves while the run
goes on (RUNNING or PAUSED, any exit code, even 0 after a forged "done") was not.

The supervisor's own phases (STARTING -> RUNNING -> STOPPING -> DONE) are the same kind of
table (`PHASES`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class TransitionError(RuntimeError):
    """An event a state does not allow; nothing changed."""


class ChildState(enum.Enum):
    STARTING = "starting"
    RUNNING = "running"
    PAUSED = "paused"
    CRASHED = "crashed"  # killed by a planned crash fault
    STOPPING = "stopping"  # the launcher asked it to end
    EXITED = "exited"


class ChildEvent(enum.Enum):
    STARTED = "started"
    PAUSE = "pause"
    RESUME = "resume"
    CRASH = "crash"
    STOP = "stop"
    EXIT = "exit"


S, E = ChildState, ChildEvent
CHILD_TRANSITIONS: dict[tuple[ChildState, ChildEvent], ChildState] = {
    (S.STARTING, E.STARTED): S.RUNNING,
    (S.STARTING, E.STOP): S.STOPPING,
    (S.STARTING, E.EXIT): S.EXITED,
    (S.RUNNING, E.PAUSE): S.PAUSED,
    (S.RUNNING, E.CRASH): S.CRASHED,
    (S.RUNNING, E.STOP): S.STOPPING,
    (S.RUNNING, E.EXIT): S.EXITED,
    (S.PAUSED, E.RESUME): S.RUNNING,
    (S.PAUSED, E.CRASH): S.CRASHED,
    (S.PAUSED, E.STOP): S.STOPPING,
    (S.PAUSED, E.EXIT): S.EXITED,
    (S.CRASHED, E.EXIT): S.EXITED,
    (S.CRASHED, E.STOP): S.CRASHED,  # already going: the stop changes nothing
    (S.STOPPING, E.STOP): S.STOPPING,
    (S.STOPPING, E.EXIT): S.EXITED,
}
EXPECTED_EXIT_FROM = {S.STOPPING, S.CRASHED}


@dataclass
class ChildMachine:
    state: ChildState = ChildState.STARTING
    history: list[ChildState] = field(default_factory=list)
    exit_expected: bool | None = None  # set at EXIT

    def step(self, event: ChildEvent) -> ChildState:
        nxt = CHILD_TRANSITIONS.get((self.state, event))
        if nxt is None:
            raise TransitionError(f"child: {event.value} in state {self.state.value}")
        if event is ChildEvent.EXIT:
            self.exit_expected = self.state in EXPECTED_EXIT_FROM
        if nxt is not self.state:
            self.history.append(self.state)
        self.state = nxt
        return nxt

    @property
    def crashed_by_plan(self) -> bool:
        return self.state is S.CRASHED or S.CRASHED in self.history

    @property
    def stopped_by_us(self) -> bool:
        return self.state is S.STOPPING or S.STOPPING in self.history


class Phase(enum.Enum):
    STARTING = "starting"
    RUNNING = "running"
    STOPPING = "stopping"
    DONE = "done"


PHASES = {
    Phase.STARTING: {Phase.RUNNING, Phase.STOPPING},
    Phase.RUNNING: {Phase.STOPPING},
    Phase.STOPPING: {Phase.DONE},
    Phase.DONE: set(),
}


def next_phase(now: Phase, want: Phase) -> Phase:
    if want not in PHASES[now]:
        raise TransitionError(f"supervisor: {now.value} -> {want.value} not allowed")
    return want
