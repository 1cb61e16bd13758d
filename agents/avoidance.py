"""Anti-collision keeping robots at least d_s = 0.5 m apart (paper section V.A names d_s,
never the rule; ours is in docs/method.md).

Speed cap: for every sensed robot in the front half-plane (cos(bearing) > 0) the robot may
close at most half of the gap above d_s + margin in one step, so two robots closing on each
other never cross d_s + margin (the distance shrinks by at most the projection of each
displacement on the line between them). Steering: a robot closer than `steer_range_m` in
front adds a turn away from it, so blocked robots go around instead of waiting forever.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

SAFE_DISTANCE_M = 0.5  # d_s, paper section V.A
MARGIN_M = 0.05  # kept on top of d_s against noise and rounding
STEER_RANGE_M = 1.0
STEER_GAIN_RPS = 1.5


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
               steer_range_m: float = STEER_RANGE_M, gain: float = STEER_GAIN_RPS,
               d_safe_m: float = SAFE_DISTANCE_M) -> float:
    """Turn rate (rad/s) away from the closest robot ahead within steer_range_m, else 0."""
    best = None
    for rng, brg in neighbours:
        if rng < steer_range_m and math.cos(brg) > 0.0 and (best is None or rng < best[0]):
            best = (rng, brg)
    if best is None:
        return 0.0
    rng, brg = best
    strength = min(1.0, (steer_range_m - rng) / (steer_range_m - d_safe_m))
    return -gain * strength * (1.0 if brg >= 0.0 else -1.0)


def apply(v: float, w: float, neighbours: list[tuple[float, float]], dt_s: float,
          w_max: float) -> tuple[float, float]:
    """(v, w) after the speed cap and the steering term."""
    v = min(v, speed_cap(neighbours, dt_s))
    w = max(-w_max, min(w_max, w + steer_away(neighbours)))
    return (v, w)
