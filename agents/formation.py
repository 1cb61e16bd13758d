"""Roles and targets: the V-formation cascade (the paper's ref. yang2018VShapeda).

1. The leader broadcasts its heading.
2. A robot that senses the leader picks a side from where it sits in the leader's frame and
   broadcasts side + the leader heading (hops = 1).
3. A robot that cannot sense the leader copies the side of the nearest robot that has one and
   relays the leader heading of the neighbour fewest hops from the leader (hops + 1).
4. Each robot follows the closest robot "in front on the inner side": the leader or a robot of
   its own wing that is already in formation ("formed": tracking its own slot closely),
   nearer the leader along the wing's line by more than AHEAD_MARGIN_M, and that no closer
   robot of its wing already follows ("taken": a neighbour of the same wing broadcasts that
   target with a smaller distance). The V thus grows from the leader outwards, one slot at a time
   per wing tail, instead of robots chasing each other far from it.

Why this is a V (docs/method.md): a wing's robots only follow the leader or robots strictly
nearer the leader along one direction (the wing's line), so follow edges cannot form a
cycle; the taken rule leaves at most one follower per target and wing once claims are
visible, so each wing is a chain.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from model.geometry import LEFT, NO_SIDE, RIGHT

AHEAD_MARGIN_M = 0.25  # < l_d = 1 m, the spacing of the V along a wing
KEEP_AHEAD_M = -0.3  # the current target stays valid while at least this far ahead (hysteresis)
SWITCH_HYSTERESIS_M = 0.3  # a closer candidate must be this much closer to replace the target
JOIN_BEYOND_M = 3.0  # a joining robot aims this far beyond its wing's tail ...
JOIN_OUTSIDE_M = 2.0  # ... and this far off the wing line, on the side it is on
CORRIDOR_M = 1.5  # waiting robots keep this far off the line beyond the tail ...
CORRIDOR_PUSH = 2.0  # ... pushed out by this many metres per metre inside it
CORRIDOR_AHEAD_M = 6.0  # the corridor runs this far past the join point
WAIT_SPACING_M = 2.0  # robots waiting to join keep about this far from each other ...
WING_CLEARANCE_M = 1.2  # ... and this far from robots in the wing
BESIDE_LEADER_M = 1.5  # robots coming from ahead pass the leader at twice this distance
CLAIM_MARGIN_M = 0.3  # to take a robot another follows, be closer than that follower by this
FLOCK_SPACING_M = 1.5  # flocking: a robot stops this far short of its neighbours' centroid


class Seen(NamedTuple):
    """One sensed robot: detection plus its last broadcast (None for a silent body).
    A NamedTuple: robots build one per neighbour per tick, and it is 3x cheaper to make
    than a frozen dataclass."""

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


def along(seen: Seen, own_heading: float, direction: float) -> float:
    """How far ahead of this robot a sensed robot is along `direction` (compass, rad), m."""
    dx, dy = offset(seen, own_heading)
    return dx * math.cos(direction) + dy * math.sin(direction)


def claims_of(me: int, side: int, neighbours: list[Seen]) -> dict[int, list[tuple[float, int]]]:
    """{target id: [(distance, follower id), ...]} broadcast by the neighbours of my wing."""
    out: dict[int, list[tuple[float, int]]] = {}
    for s in neighbours:
        bc = s.bc
        if bc is not None and s.id != me and bc["side"] == side and bc["target"] >= 0:
            out.setdefault(bc["target"], []).append((bc["tdist"], s.id))
    return out


def taken_by_other(cand: Seen, me: int, claims: dict[int, list[tuple[float, int]]],
                   current: int | None) -> bool:
    """A neighbour of my wing follows `cand` and keeps it against me: if I follow `cand`
    too, the smaller (distance, id) keeps it; if I do not yet, I must be closer by
    CLAIM_MARGIN_M to take it (the incumbent's advantage, so claims do not churn)."""
    rivals = claims.get(cand.id, ())
    if cand.id == current:
        return any((d, i) < (cand.range_m, me) for d, i in rivals)
    return any(d < cand.range_m + CLAIM_MARGIN_M for d, _ in rivals)


def select_target(
    me: int, side: int, own_heading: float, leader_heading: float,
    neighbours: list[Seen], current: int | None, claims_heard: bool = True,
) -> Seen | None:
    """Step 4 of the cascade: the target to follow, or None (`Robot._untracked` then).
    claims_heard False (the ablation of the paper's information, docs/method.md): no use
    of the neighbours' "formed", "target" and "tdist": the nearest robot of my wing ahead."""
    if side not in (LEFT, RIGHT):
        return None
    # "ahead" is towards the leader along my wing's line (front-left for the right wing,
    # front-right for the left: the paper's top-left / top-right). Measured along the
    # leader's heading instead, robots waiting just outside the wing stood level with its
    # tail and could not take it for seconds after each join (N = 51)
    toward_leader = wing_direction(leader_heading, side) + math.pi
    ahead = [
        s for s in neighbours
        if s.bc is not None
        and (s.role == "leader" or (s.bc.get("side") == side
                                    and (not claims_heard or s.bc.get("formed")
                                         or s.id == current)))
        and along(s, own_heading, toward_leader) > (
            KEEP_AHEAD_M if s.id == current else AHEAD_MARGIN_M)
    ]
    claims = claims_of(me, side, neighbours) if ahead and claims_heard else {}
    cands = [s for s in ahead if not taken_by_other(s, me, claims, current)]
    if not cands:
        return None
    best = min(cands, key=lambda s: (s.range_m, s.id))
    keep = next((s for s in cands if s.id == current), None)
    if keep is not None and keep.range_m <= best.range_m + SWITCH_HYSTERESIS_M:
        return keep
    return best


def wing_direction(leader_heading: float, side: int) -> float:
    """Direction (rad, compass frame) in which a wing extends from the leader: behind and
    to the right for the right wing, behind and to the left for the left wing."""
    return leader_heading + math.pi - side * math.pi / 4.0


def join_point(leader_offset: tuple[float, float], leader_heading: float, side: int,
               own_heading: float, neighbours: list[Seen],
               tail_hint_m: float = 0.0) -> tuple[float, float]:
    """Where a robot with nobody to follow heads (compass-frame offset from itself): on its
    wing's line, JOIN_BEYOND_M beyond the farthest robot of that wing it senses that is in
    formation (formed: tracking a chain of formed robots back to the leader), and
    JOIN_OUTSIDE_M off the line on the side of it the robot is on, so waiting robots neither
    crowd the free slot nor drive through the wing. A waiting robot inside the corridor the
    wing will grow into (CORRIDOR_M either side of its line, from the tail to just past the
    join point) is pushed out of it: a crowd of waiting robots on the wing's extension
    blocks the slots the next joiners must reach (N = 51 jammed that way, docs/method.md).
    `tail_hint_m`: how far out the tail is known to be (the relayed wing length) when it is
    beyond my sensor range."""
    wd = wing_direction(leader_heading, side)
    ux, uy = math.cos(wd), math.sin(wd)
    lx, ly = leader_offset
    tail = tail_hint_m
    for s in neighbours:
        if (s.bc is None or s.bc.get("side") != side or s.bc.get("target", -1) < 0
                or not s.bc.get("formed")):
            continue
        ox, oy = offset(s, own_heading)
        tail = max(tail, (ox - lx) * ux + (oy - ly) * uy)
    out = wd - side * math.pi / 2.0  # perpendicular to the wing, away from the V's inside
    nx, ny = math.cos(out), math.sin(out)
    along_me = -lx * ux - ly * uy  # my position from the leader, along the wing ...
    lat_me = -lx * nx - ly * ny  # ... and off its line (positive: outside the V)
    off = 1.0 if lat_me >= 0.0 else -1.0
    reach = tail + JOIN_BEYOND_M
    lat = off * JOIN_OUTSIDE_M
    near_tail = tail - CORRIDOR_M < along_me < reach + CORRIDOR_AHEAD_M  # robots far out
    # on the line just come in: a corridor sweeping with a moving swarm would carry them away
    if near_tail and abs(lat_me) < CORRIDOR_M:  # out of it, on towards the join point
        # (which lies outside it: a goal on the corridor's edge held robots still, N = 51)
        lat = off * (JOIN_OUTSIDE_M + CORRIDOR_PUSH * (CORRIDOR_M - abs(lat_me)))
    jx = lx + reach * ux + lat * nx
    jy = ly + reach * uy + lat * ny
    return _around_leader(leader_offset, leader_heading, side, (jx, jy))


def chain_behind(me: int, side: int, neighbours: list[Seen]) -> int:
    """Longest `chain` broadcast by a formed robot of wing `side` that follows me: my
    follower's count of the formed robots behind it (a count that flows back along each
    wing to the leader, one hop per tick)."""
    best = 0
    for s in neighbours:
        bc = s.bc
        if (bc is not None and bc["target"] == me and bc["side"] == side and bc["formed"]
                and bc["chain"] > best):
            best = int(bc["chain"])
    return best


def waiting_repulsion(neighbours: list[Seen], own_heading: float) -> tuple[float, float]:
    """Push (compass frame, m) away from nearby robots that also wait to join (target -1),
    and from robots already in the wing closer than WING_CLEARANCE_M: waiting robots spread
    around their join point instead of piling up in a knot that anti-collision can no longer
    untie, and keep clear of the wing they wait for."""
    px = py = 0.0
    for s in neighbours:
        if s.bc is None or s.role == "leader":
            continue
        spacing = WAIT_SPACING_M if s.bc.get("target", -1) < 0 else WING_CLEARANCE_M
        if s.range_m >= spacing:
            continue
        ox, oy = offset(s, own_heading)
        k = (spacing - s.range_m) / max(s.range_m, 1e-6)
        px -= k * ox
        py -= k * oy
    return (px, py)


def _around_leader(leader: tuple[float, float], leader_heading: float, side: int,
                   goal: tuple[float, float]) -> tuple[float, float]:
    """A robot ahead of the leader whose straight way to `goal` passes close to the leader
    first heads for a point beside the leader on its own wing's side: robots coming from
    the front would otherwise block the leader's way (and the leader, which keeps d_s from
    them, would stop)."""
    hx, hy = math.cos(leader_heading), math.sin(leader_heading)
    if -leader[0] * hx - leader[1] * hy < -BESIDE_LEADER_M:  # I am behind the leader
        return goal
    gx, gy = goal
    seg = gx * gx + gy * gy
    t = 0.0 if seg == 0.0 else max(0.0, min(1.0, (leader[0] * gx + leader[1] * gy) / seg))
    if math.hypot(leader[0] - t * gx, leader[1] - t * gy) > BESIDE_LEADER_M:
        return goal
    lat = leader_heading + side * math.pi / 2.0  # the wing side of the leader (right: -pi/2)
    return (leader[0] + BESIDE_LEADER_M * math.cos(lat) + BESIDE_LEADER_M * math.cos(lat),
            leader[1] + BESIDE_LEADER_M * math.sin(lat) + BESIDE_LEADER_M * math.sin(lat))


def flock_reference(neighbours: list[Seen],
                    own_heading: float) -> tuple[float, float, float] | None:
    """Flocking mode: (x, y) of the centroid of the neighbours that broadcast, in this robot's
    frame, pulled in only to FLOCK_SPACING_M of it (a reference on the centroid itself packs
    the flock against anti-collision and it jams), and the circular mean of their headings
    (absolute). None if nobody broadcasts."""
    talking = [s for s in neighbours if s.bc is not None]
    if not talking:
        return None
    cx = sum(s.range_m * math.cos(s.bearing_rad) for s in talking) / len(talking)
    cy = sum(s.range_m * math.sin(s.bearing_rad) for s in talking) / len(talking)
    d = math.hypot(cx, cy)
    pull = max(0.0, 1.0 - FLOCK_SPACING_M / d) if d > 0 else 0.0  # stop short of the centroid
    headings = [float(s.bc["heading"]) for s in talking if s.bc is not None]
    return (pull * cx, pull * cy,
            math.atan2(sum(map(math.sin, headings)), sum(map(math.cos, headings))))


__all__ = ["LEFT", "RIGHT", "NO_SIDE", "Seen", "select_target", "side_from_leader"]
