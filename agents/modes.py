"""A robot's control mode: one enum, one table of allowed transitions, one pure function.

Theory of operation. Each tick a robot is in exactly one mode, which says what produces its
command (agents.robot):

- LEADING: it leads; the route, not a slot, gives its command (agents.route).
- UNTRACKED: a follower with no slot to track: it heads for the join point of its wing, from
  the relayed or dead-reckoned offset to the leader, or waits where it is (no leader heard,
  no side yet). A robot starts here, and comes back here whenever its target is lost.
- HOLDING: the leader is lost, nobody is left to follow and an election runs (or the robot
  was in formation): it stands still until a leader is elected.
- TRACKING: the incremental PID on the error to its slot (eq. (3)-(6)), BSO-tuned gains.
- REAPPROACH: its slot stands still and lies behind or beside it; a unicycle with v >= 0
  cannot get there by tracking, so it drives round to a point behind the slot.
- ALIGNING: it has reached that point: within a looser radius it turns on the spot to the
  slot's heading (arriving the wrong way round it would be past the slot again at once);
  pushed beyond the radius, it drives back to the point, still in this mode.

Events say what the robot found this tick. Entering TRACKING by NEW_SLOT restarts the PID
history, the slot-velocity estimate and the tuner; leaving REAPPROACH or ALIGNING for
TRACKING (SLOT_AHEAD, ALIGNED) restarts only the PID history. `formed` (in formation, with
hysteresis on the tracking error) is not a mode: it is a quality of the tracking that a
robot keeps while it circles back, and it is broadcast.

`next_mode(mode, event)` is pure: an event that the table does not allow from a mode raises
`IllegalTransitionError`, and nothing changes (the h11 way: a table is easier to check than
flags set in many places).
"""

from __future__ import annotations

import enum


class Mode(enum.Enum):
    LEADING = "leading"
    UNTRACKED = "untracked"
    HOLDING = "holding"
    TRACKING = "tracking"
    REAPPROACH = "reapproach"
    ALIGNING = "aligning"


class ModeEvent(enum.Enum):
    ELECTED = "elected"  # the election made me the leader
    STEPPED_DOWN = "stepped_down"  # a better live claim reached me
    NO_SLOT = "no_slot"  # no slot to track this tick (no target, or no reference)
    HOLD = "hold"  # no leader, nobody to follow, an election runs: stand still
    NEW_SLOT = "new_slot"  # a slot to track afresh: a new target, or tracking after a gap
    SLOT_UNREACHABLE = "slot_unreachable"  # the slot is still and behind or beside me
    ARRIVED = "arrived"  # I am at the point behind the slot
    ALIGNED = "aligned"  # ... and face the slot's way
    SLOT_AHEAD = "slot_ahead"  # the slot is ahead and I face its way: track it forward


FOLLOWING = frozenset(m for m in Mode if m is not Mode.LEADING)
ON_SLOT = frozenset({Mode.TRACKING, Mode.REAPPROACH, Mode.ALIGNING})  # a slot error known
CIRCLING = frozenset({Mode.REAPPROACH, Mode.ALIGNING})


def _table() -> dict[tuple[Mode, ModeEvent], Mode]:
    t: dict[tuple[Mode, ModeEvent], Mode] = {}
    for m in FOLLOWING:
        t[(m, ModeEvent.ELECTED)] = Mode.LEADING
        t[(m, ModeEvent.NO_SLOT)] = Mode.UNTRACKED
        t[(m, ModeEvent.HOLD)] = Mode.HOLDING
        t[(m, ModeEvent.NEW_SLOT)] = Mode.TRACKING
    t[(Mode.LEADING, ModeEvent.STEPPED_DOWN)] = Mode.UNTRACKED
    t[(Mode.TRACKING, ModeEvent.SLOT_UNREACHABLE)] = Mode.REAPPROACH
    t[(Mode.REAPPROACH, ModeEvent.ARRIVED)] = Mode.ALIGNING
    t[(Mode.ALIGNING, ModeEvent.ARRIVED)] = Mode.ALIGNING  # still there (within NEAR)
    t[(Mode.ALIGNING, ModeEvent.ALIGNED)] = Mode.TRACKING
    for c in CIRCLING:
        t[(c, ModeEvent.SLOT_AHEAD)] = Mode.TRACKING
    return t


TRANSITIONS: dict[tuple[Mode, ModeEvent], Mode] = _table()


class IllegalTransitionError(ValueError):
    """An event the table does not allow in a mode: a bug in the caller, never a fault."""


def next_mode(mode: Mode, event: ModeEvent) -> Mode:
    """The mode after `event` in `mode`; raises IllegalTransitionError if the table forbids it."""
    try:
        return TRANSITIONS[(mode, event)]
    except KeyError:
        raise IllegalTransitionError(f"{event.value} is not allowed in mode {mode.value}") from None


def initial_mode(leader: bool) -> Mode:
    """A robot starts leading (robot 0) or untracked (every follower, and a restarted one)."""
    return Mode.LEADING if leader else Mode.UNTRACKED
