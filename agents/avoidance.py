"""Anti-collision keeping robots at least d_s = 0.5 m apart (paper section V.A names d_s,
never the rule; ours is in docs/method.md).

Speed cap: for every sensed robot in the front half-plane (cos(bearing) > 0) the robot may
close at most half of the gap above d_s + margin in one step, so two robots closing on each
other never cross d_s + margin (the distance shrinks by at most the projection of each
displacement on the line between them). Steering: a robot closer than `steer_range_m` in
front blends in a turn onto the tangent past it, so blocked robots go around instead of
waiting forever (a plain additive term settles where it cancels the wanted turn: deadlock).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

SAFE_DISTANCE_M = 0.5  # d_s, paper section V.A
MARGIN_M = 0.05  # kept on top of d_s against noise and rounding
STEER_RANGE_M = 0.8  # well inside l_d = 1 m, so a robot never steers away from its own target
CREEP_MPS = 0.2  # forward speed kept while steering around a neighbour
ABEAM_COS = 0.05  # a robot whose bearing cosine is below this is not ahead (about 87 deg)
TANGENT_CLEAR_RAD = 0.15  # the tangent puts the robot passed this far behind abeam
TANGENT_GAIN = 0.5  # share of the heading change onto the tangent made in one step
BLOCKED_SHARE = 0.5  # the speed cap leaves less than this share of the wanted speed: blocked
HEAD_ON_RAD = 0.2  # a robot within this bearing of dead ahead is passed on the right


def speed_cap(neighbours: Iterable[tuple[float, float]], dt_s: float,
              d_safe_m: float = SAFE_DISTANCE_M + MARGIN_M, extra_m: float = 0.0) -> float:
    """Largest forward speed allowed by the (range, bearing) of the sensed robots; `extra_m`
    is kept on top of every limit (noisy ranges: the robot's estimate of their spread)."""
    cap = math.inf
    for rng, brg in neighbours:
        c = math.cos(brg)
        if c <= 0.0:  # behind: moving on opens the gap
            continue
        # nearly abeam, a robot at the margin's edge must still be free to drive on (it
        # closes in only to second order): there the margin is the buffer and d_s itself
        # the limit. Exempting abeam robots outright let two robots chattering side by side
        # creep 0.4 mm closer every other tick, to 0.499 m (N = 51, seed 8)
        floor = (d_safe_m if c > ABEAM_COS else SAFE_DISTANCE_M) + extra_m
        cap = min(cap, max(0.0, rng - floor) / (2.0 * dt_s * c))
    return cap


def steer_away(neighbours: Iterable[tuple[float, float]],
               steer_range_m: float = STEER_RANGE_M,
               d_safe_m: float = SAFE_DISTANCE_M,
               goal_bearing: float | None = None) -> tuple[float, float]:
    """(heading change, strength in [0, 1]) that puts the closest robot ahead within
    steer_range_m abeam, at +-90 degrees: strength 1 at d_s, 0 at steer_range_m. Moving on
    that tangent goes around the robot (its bearing cosine is 0 there, so the speed cap
    allows full speed); turning fully away instead swung a robot whose goal lies behind a
    neighbour back and forth at the edge of the front half-plane, each tick (a deadlock at
    N = 51). With a goal (its bearing, rad), the tangent nearer the goal's way is taken;
    without, a robot left of ahead is passed keeping it on the left, one right of ahead on
    the right; one nearly dead ahead (|bearing| < HEAD_ON_RAD) is passed keeping right, so
    two robots meeting head-on never mirror each other."""
    best = None
    for rng, brg in neighbours:
        if rng < steer_range_m and math.cos(brg) > ABEAM_COS and (best is None or rng < best[0]):
            best = (rng, brg)
    if best is None:
        return (0.0, 0.0)
    rng, brg = best
    strength = min(1.0, max(0.0, (steer_range_m - rng) / (steer_range_m - d_safe_m)))
    # keep it on my left / right, a little behind abeam (TANGENT_CLEAR_RAD): exactly abeam, a
    # robot touching d_s is still "ahead" by a hair and the speed cap held it (a deadlock)
    keep_left = brg - math.pi / 2.0 - TANGENT_CLEAR_RAD
    keep_right = brg + math.pi / 2.0 + TANGENT_CLEAR_RAD
    if goal_bearing is not None:
        def off(a: float) -> float:
            return abs(math.remainder(a - goal_bearing, 2.0 * math.pi))
        return (keep_left if off(keep_left) <= off(keep_right) else keep_right, strength)
    on_left = brg > 0.0 or abs(brg) < HEAD_ON_RAD  # pass it on my left (I keep right)
    return (keep_left if on_left else keep_right, strength)


def apply(v: float, w: float, neighbours: list[tuple[float, float]], dt_s: float,
          w_max: float, goal_bearing: float | None = None,
          extra_m: float = 0.0) -> tuple[float, float]:
    """(v, w) after the speed cap and the steering term: the wanted turn rate is blended,
    by the closest robot's proximity, with the turn onto the tangent past it (the one
    towards `goal_bearing`, where the robot heads, rad in its frame, if given)."""
    turn, strength = steer_away(neighbours, goal_bearing=goal_bearing)
    # steer by how much forward motion is wanted: a turn on the spot is left alone (it
    # moves nobody closer; a robot turning to its slot's heading next to a neighbour was
    # flipped back each tick), and a robot asking for a little speed is steered a little
    # (an all-or-nothing blend chattered at v = 0+, a deadlock at N = 51)
    strength *= min(1.0, max(0.0, v) / CREEP_MPS)
    if strength > 0.0:
        # going around a robot, keep creeping forward: a robot that only rotates while a
        # neighbour blocks its way swings back and forth (deadlock)
        v = max(v, strength * CREEP_MPS)
        w_t = max(-w_max, min(w_max, TANGENT_GAIN * turn / dt_s))
        cap = speed_cap(neighbours, dt_s, extra_m=extra_m)
        # blocked (the cap takes most of the speed wanted): onto the tangent alone; a blend
        # with the wanted turn could settle facing the neighbour, still (a deadlock)
        w = w_t if cap < BLOCKED_SHARE * v else (1.0 - strength) * w + strength * w_t
        return (min(v, cap), max(-w_max, min(w_max, w)))
    v = min(v, speed_cap(neighbours, dt_s, extra_m=extra_m))
    return (v, max(-w_max, min(w_max, w)))


FREE_STEP_RAD = math.pi / 12.0  # free_bearing tries every 15 degrees
FREE_RANGE_M = 1.5  # ... against the robots within this range


def free_bearing(neighbours: Iterable[tuple[float, float]], goal_bearing: float | None = None,
                 range_m: float = FREE_RANGE_M) -> float:
    """The bearing (rad, own frame) farthest in angle from every robot within range_m, the
    nearer robots counting more (angular distance times range / range_m); ties go to the one
    nearest the goal's bearing. A way out for a robot wedged between bodies (robust mode)."""
    near = [(r, b) for r, b in neighbours if r < range_m]
    goal = 0.0 if goal_bearing is None else goal_bearing
    best, best_key = goal, None
    k = 0
    while k * FREE_STEP_RAD < 2.0 * math.pi - 1e-9:
        cand = -math.pi + k * FREE_STEP_RAD
        clear = min((abs(math.remainder(cand - b, 2.0 * math.pi)) * (r / range_m)
                     for r, b in near), default=math.pi)
        key = (round(clear, 9), -abs(math.remainder(cand - goal, 2.0 * math.pi)))
        if best_key is None or key > best_key:
            best, best_key = cand, key
        k += 1
    return best


PASS_GAP_M = 2.0 * (SAFE_DISTANCE_M + MARGIN_M) + 0.1  # two bodies closer than this: a wall
DETOUR_CLEAR_M = SAFE_DISTANCE_M + MARGIN_M + 0.1  # a way passes bodies this far off
DETOUR_EDGE_RAD = 0.1  # and heads this much outside a wall's edge


def detour(bodies: list[tuple[float, float]], goal_bearing: float, goal_dist_m: float,
           prefer: int = 0) -> tuple[float, int] | None:
    """The way round a wall of bodies on the way to a goal (own frame, rad), or None when
    the way is free. Bodies (range, bearing) closer to each other than PASS_GAP_M make one
    wall (no robot fits between them); a wall blocks when one of its bodies lies within
    DETOUR_CLEAR_M of the straight way to the goal. The answer is (bearing, side): just
    outside the wall's left (+1) or right (-1) edge as seen from here, the edge nearer the
    goal's way, or `prefer` (the side taken last tick, so the choice does not flip).
    Anti-collision alone steers past the nearest body only, onto the tangent that leads
    into the next one of the wall: a robot behind two bodies 0.9 m apart turned back and
    forth between them for the rest of a run (robust mode, docs/robust.md)."""
    pts = [(r * math.cos(b), r * math.sin(b)) for r, b in bodies]
    gx, gy = math.cos(goal_bearing), math.sin(goal_bearing)

    def blocks(i: int) -> bool:
        x, y = pts[i]
        t = x * gx + y * gy
        return 0.0 < t < goal_dist_m + DETOUR_CLEAR_M and abs(x * gy - y * gx) < DETOUR_CLEAR_M

    first = min((i for i in range(len(pts)) if blocks(i)), key=lambda i: bodies[i][0],
                default=None)
    if first is None:
        return None
    wall, todo = {first}, [first]  # the bodies linked to the nearest blocking one
    while todo:
        i = todo.pop()
        for j in range(len(pts)):
            if j not in wall and math.dist(pts[i], pts[j]) < PASS_GAP_M:
                wall.add(j)
                todo.append(j)
    left = right = 0.0
    for i in wall:
        r, b = bodies[i]
        a = math.remainder(b - goal_bearing, 2.0 * math.pi)
        h = math.asin(min(1.0, DETOUR_CLEAR_M / max(r, 1e-9)))
        left, right = max(left, a + h), min(right, a - h)
    side = prefer if prefer in (-1, 1) else (1 if left <= -right else -1)
    edge = left + DETOUR_EDGE_RAD if side == 1 else right - DETOUR_EDGE_RAD
    if abs(edge) > math.pi:  # walled in on this side: try the other
        side = -side
        edge = left + DETOUR_EDGE_RAD if side == 1 else right - DETOUR_EDGE_RAD
        if abs(edge) > math.pi:
            return None
    return (goal_bearing + edge, side)
