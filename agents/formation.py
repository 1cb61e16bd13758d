"""Roles and targets: the V-formation cascade (the paper's ref. yang2018VShapeda).

1. The leader broadcasts its heading.
2. A robot that senses the leader picks a side from where it sits in the leader's frame and
   broadcasts side + the leader heading (hops = 1).
3. A robot that cannot sense the leader copies the side of the nearest robot that has one and
   relays the leader heading of the neighbour fewest hops from the leader (hops + 1).
4. Each robot follows the closest robot "in front on the inner side": the leader or a robot of
   its own wing that is ahead of it along the leader heading by more than AHEAD_MARGIN_M,
   and that no closer robot of its wing already follows ("taken": a neighbour of the same
   wing broadcasts that target with a smaller (distance, id)).

Why this is a V (docs/method.md): a wing's robots only follow the leader or robots strictly
ahead of them along one direction, so follow edges cannot form a cycle; the taken rule leaves
at most one follower per target and wing once claims are visible, so each wing is a chain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from agents.geometry import LEFT, NO_SIDE, RIGHT

AHEAD_MARGIN_M = 0.25  # < l_d cos(pi/4) = 0.71 m, the along-track spacing of the V
SWITCH_HYSTERESIS_M = 0.3  # a closer candidate must be this much closer to replace the target


@dataclass(frozen=True)
class Seen:
    """One sensed robot: detection plus its last broadcast (None for a silent body)."""

    id: int
    range_m: float
    bearing_rad: float
    bc: dict[str, Any] | None

    @property
    def role(self) -> str | None:
        return None if self.bc is None else self.bc.get("role")


def offset(seen: Seen, own_heading: float) -> tuple[float, float]:
    """Compass-frame offset of a sensed robot from this robot (no global position used)."""
    a = own_heading + seen.bearing_rad
    return (seen.range_m * math.cos(a), seen.range_m * math.sin(a))


def side_from_leader(leader: Seen, own_heading: float, leader_heading: float) -> int:
    """LEFT if this robot is left of the leader's heading line, else RIGHT."""
    dx, dy = offset(leader, own_heading)  # leader minus me
    lateral = -(-dx * math.sin(leader_heading) + dy * math.cos(leader_heading))
    return LEFT if lateral > 0.0 else RIGHT


def relay_source(neighbours: list[Seen]) -> Seen | None:
    """The neighbour to take the leader heading from: the freshest leader stamp ("lseq",
    the leader's own sequence number as relayed), then fewest hops, then nearest, then id.
    A stamp that stops growing means the relay has lost the leader (docs/method.md)."""
    best: Seen | None = None
    best_key: tuple[float, ...] | None = None
    for s in neighbours:
        bc = s.bc
        if bc is None or bc.get("lh") is None or bc.get("hops", -1) < 0:
            continue
        key = (-bc["lseq"], bc["hops"], s.range_m, s.id)
        if best_key is None or key < best_key:
            best, best_key = s, key
    return best


def nearest_with_side(neighbours: list[Seen]) -> Seen | None:
    """The nearest neighbour broadcasting a side (ties by id)."""
    sided = [s for s in neighbours if s.bc is not None and s.bc.get("side", NO_SIDE) != NO_SIDE]
    return min(sided, key=lambda s: (s.range_m, s.id), default=None)


def along(seen: Seen, own_heading: float, leader_heading: float) -> float:
    """How far ahead of this robot a sensed robot is, along the leader heading (m)."""
    dx, dy = offset(seen, own_heading)
    return dx * math.cos(leader_heading) + dy * math.sin(leader_heading)


def taken_by_other(cand: Seen, me: int, side: int, neighbours: list[Seen]) -> bool:
    """A neighbour of my wing follows `cand` from closer than I am (ties: smaller id)."""
    for s in neighbours:
        bc = s.bc
        if (bc is not None and s.id != me and bc.get("side") == side
                and bc.get("target") == cand.id
                and (bc.get("tdist", math.inf), s.id) < (cand.range_m, me)):
            return True
    return False


def select_target(
    me: int, side: int, own_heading: float, leader_heading: float,
    neighbours: list[Seen], current: int | None,
) -> tuple[Seen | None, bool]:
    """Step 4 of the cascade: (the target to follow or None, whether robots of my wing are
    ahead of me but all taken). `Robot._untracked` decides what a robot without one does."""
    if side not in (LEFT, RIGHT):
        return (None, False)
    ahead = [
        s for s in neighbours
        if s.bc is not None
        and (s.role == "leader" or s.bc.get("side") == side)
        and along(s, own_heading, leader_heading) > AHEAD_MARGIN_M
    ]
    cands = [s for s in ahead if not taken_by_other(s, me, side, neighbours)]
    if not cands:
        return (None, bool(ahead))
    best = min(cands, key=lambda s: (s.range_m, s.id))
    keep = next((s for s in cands if s.id == current), None)
    if keep is not None and keep.range_m <= best.range_m + SWITCH_HYSTERESIS_M:
        return (keep, False)
    return (best, False)


def flock_reference(neighbours: list[Seen], own_heading: float) -> tuple[float, float, float] | None:
    """Flocking mode: (x, y) of the centroid of the neighbours that broadcast, in this robot's
    frame, and the circular mean of their headings (absolute). None if nobody broadcasts."""
    talking = [s for s in neighbours if s.bc is not None]
    if not talking:
        return None
    cx = sum(s.range_m * math.cos(s.bearing_rad) for s in talking) / len(talking)
    cy = sum(s.range_m * math.sin(s.bearing_rad) for s in talking) / len(talking)
    sx = sum(math.sin(s.bc["heading"]) for s in talking)  # type: ignore[index]
    cxh = sum(math.cos(s.bc["heading"]) for s in talking)  # type: ignore[index]
    return (cx, cy, math.atan2(sx, cxh))


__all__ = ["LEFT", "RIGHT", "NO_SIDE", "Seen", "select_target", "side_from_leader"]
