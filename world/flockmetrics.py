"""Ground-truth scoring of a flocking run (behaviour "flocking"): no V, so no slot errors.

A flock is judged by four numbers per tick, over the robots present in the world:

- order parameter: |mean of the unit heading vectors| (1: all headings equal, ~0: none
  shared); the usual polarisation measure of flocking (Vicsek et al. 1995).
- cohesion radius (m): the largest distance from a robot to the centroid of the flock, the
  radius of the smallest centroid-centred disc holding every robot (the max, not the mean,
  so that one straggler shows).
- minimum separation (m): as for formation runs (world.sensing.min_separation).
- groups: connected components of the sensing graph, robots i and j linked when they are
  within the sensor range (10 m, world.sensing.SENSOR_RANGE_M); 1 means one flock.

`FlockSeries` keeps their run statistics; `FlockSeries.summary` adds the values at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from world.sensing import SENSOR_RANGE_M, min_separation

TAIL_STEPS = 100  # the *_tail_mean values average the last this many steps (as mean_error_m)


def order_parameter(theta_rad: np.ndarray) -> float:
    """|mean of the unit heading vectors| of headings (K,) rad, in [0, 1]; NaN for none."""
    if theta_rad.size == 0:
        return math.nan
    return float(math.hypot(float(np.mean(np.cos(theta_rad))), float(np.mean(np.sin(theta_rad)))))


def cohesion_radius(xy_m: np.ndarray) -> float:
    """Largest distance (m) from a position of xy_m (K, 2) to their centroid; NaN for none."""
    if len(xy_m) == 0:
        return math.nan
    d = xy_m - xy_m.mean(axis=0)
    return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def group_count(poses: np.ndarray, range_m: float = SENSOR_RANGE_M) -> int:
    """Connected components of the graph 'within range_m' over poses (K, >=2); 0 for none.

    The reachability matrix is closed by repeated squaring (log2 of the graph's diameter
    matrix products); robots with the same row are one component.
    """
    if len(poses) == 0:
        return 0
    dist = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1])
    reach = (dist <= range_m).astype(float)  # the diagonal is 0 m: every robot reaches itself
    while True:
        closed = ((reach @ reach) > 0).astype(float)
        if np.array_equal(closed, reach):
            break
        reach = closed
    return len({row.tobytes() for row in reach.astype(bool)})


@dataclass(frozen=True)
class FlockState:
    """The flocking numbers of one set of poses (see the module docstring)."""

    order: float
    cohesion_m: float
    min_sep_m: float
    groups: int


def flock_state(poses: np.ndarray, present: np.ndarray | None = None,
                range_m: float = SENSOR_RANGE_M) -> FlockState:
    """FlockState of poses (N, 3) [x m, y m, theta rad] over the `present` robots."""
    p = poses if present is None else poses[present]
    sep = min_separation(p)
    return FlockState(order_parameter(p[:, 2]), cohesion_radius(p[:, :2]),
                      sep, group_count(p, range_m))


@dataclass
class FlockSeries:
    """The per-tick flocking numbers of a run (one `add` per scored tick)."""

    range_m: float = SENSOR_RANGE_M
    order: list[float] = field(default_factory=list)
    cohesion_m: list[float] = field(default_factory=list)
    groups: list[int] = field(default_factory=list)

    def add(self, poses: np.ndarray, present: np.ndarray | None = None) -> None:
        """Score the poses (N, 3) of one tick."""
        p = poses if present is None else poses[present]
        self.order.append(order_parameter(p[:, 2]))
        self.cohesion_m.append(cohesion_radius(p[:, :2]))
        self.groups.append(group_count(p, self.range_m))

    def summary(self, final_poses: np.ndarray, present: np.ndarray | None,
                min_sep_m: float) -> dict[str, Any]:
        """Run statistics plus the values at the final poses; `min_sep_m` over the run."""
        end = flock_state(final_poses, present, self.range_m)
        frag = sum(1 for g in self.groups if g > 1)
        return {
            "sensing_range_m": self.range_m,
            "order_parameter_final": _num(end.order),
            "order_parameter_mean": _mean(self.order),
            "order_parameter_tail_mean": _mean(self.order[-TAIL_STEPS:]),
            "order_parameter_min": _num(min(self.order, default=math.nan)),
            "cohesion_radius_m_final": _num(end.cohesion_m),
            "cohesion_radius_m_mean": _mean(self.cohesion_m),
            "cohesion_radius_m_tail_mean": _mean(self.cohesion_m[-TAIL_STEPS:]),
            "cohesion_radius_m_max": _num(max(self.cohesion_m, default=math.nan)),
            "min_separation_m": _num(min_sep_m),
            "min_separation_m_final": _num(end.min_sep_m),
            "groups_final": end.groups,
            "groups_max": max(self.groups, default=end.groups),
            "fragmented_steps": frag,
            "fragmented_fraction": frag / len(self.groups) if self.groups else None,
        }


def _num(x: float) -> float | None:
    """x, or None where it is not a finite number (JSON has no NaN)."""
    return x if math.isfinite(x) else None


def _mean(xs: list[float]) -> float | None:
    vals = [x for x in xs if math.isfinite(x)]
    return float(np.mean(vals)) if vals else None
