"""Anti-collision keeping robots at least d_s = 0.5 m apart (paper section V.A names d_s,
never the rule; ours is in docs/method.md).

Speed cap: for every sensed robot in the front half-plane (cos(bearing) > 0) the robot may
close at most half of the gap above d_s + margin in one step, so two robots closing on each
other never cross d_s + margin (the distance shrinks by at most the projection of each
displacement on the line between them). Steering: a robot closer than `steer_range_m` in
front blends in a full-rate turn away from it, so blocked robots go around instead of
waiting forever (a plain additive term settles where it cancels the wanted turn: deadlock).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

SAFE_DISTANCE_M = 0.5  # d_s, paper section V.A
MARGIN_M = 0.05  # kept on top of d_s against noise and rounding
STEER_RANGE_M = 0.8  # well inside l_d = 1 m, so a robot never steers away from its own target
CREEP_MPS = 0.2  # forward speed kept while steering around a neighbour
TURNING_RPS = 0.05  # a turn rate above this counts as wanting to move
HEAD_ON_RAD = 0.2  # a robot within this bearing of dead ahead is passed on the right


def speed_cap(neighbours: Iterable[tuple[float, float]], dt_s: float,
              d_safe_m: float = SAFE_DISTANCE_M + MARGIN_M) -> float:
    """Largest forward speed allowed by the (range, bearing) of the sensed robots."""
    cap = math.inf
    for rng, brg in neighbours:
        c = math.cos(brg)
        if c <= 0.0:
            continue
        cap = min(cap, max(0.0, rng - d_safe_m) / (2.0 * dt_s * c))
    return cap


def steer_away(neighbours: Iterable[tuple[float, float]],
               steer_range_m: float = STEER_RANGE_M,
               d_safe_m: float = SAFE_DISTANCE_M) -> tuple[float, float]:
    """(direction, strength in [0, 1]) of the turn away from the closest robot ahead within
    steer_range_m: strength 1 at d_s, 0 at steer_range_m. Direction -1 (right) or +1 (left);
    a robot nearly dead ahead (|bearing| < HEAD_ON_RAD) is passed keeping right, so two
    robots meeting head-on never mirror each other into a deadlock."""
    best = None
    for rng, brg in neighbours:
        if rng < steer_range_m and math.cos(brg) > 0.0 and (best is None or rng < best[0]):
            best = (rng, brg)
    if best is None:
        return (0.0, 0.0)
    rng, brg = best
    strength = min(1.0, max(0.0, (steer_range_m - rng) / (steer_range_m - d_safe_m)))
    direction = -1.0 if abs(brg) < HEAD_ON_RAD else (-1.0 if brg > 0.0 else 1.0)
    return (direction, strength)


def apply(v: float, w: float, neighbours: list[tuple[float, float]], dt_s: float,
          w_max: float) -> tuple[float, float]:
    """(v, w) after the speed cap and the steering term: the wanted turn rate is blended
    with a full-rate turn away from the closest robot ahead, by that robot's proximity."""
    direction, strength = steer_away(neighbours)
    if strength > 0.0 and (v > 0.0 or abs(w) > TURNING_RPS):
        # turned away from a robot, keep creeping forward: a robot that only rotates while
        # a neighbour blocks its way swings back and forth between the two (deadlock)
        v = max(v, strength * CREEP_MPS)
    v = min(v, speed_cap(neighbours, dt_s))
    w = (1.0 - strength) * w + strength * direction * w_max
    return (v, max(-w_max, min(w_max, w)))
