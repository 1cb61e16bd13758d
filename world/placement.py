"""Initial placement from a seed (paper, section V.A and its Fig. 3)."""

from __future__ import annotations

import math

import numpy as np

from world.sensing import is_connected

AREA_M = 30.0  # side of the square the robots start in: the paper's figure (11 robots, 30 m x 30 m)
MIN_START_GAP_M = 1.0  # robots start at least this far apart
MAX_ATTEMPTS = 1000


class PlacementError(RuntimeError):
    """No placement satisfying the constraints was found."""


def leader_start(n: int) -> tuple[float, float]:
    """The leader's start ((N-1)/2, (N-1)/2), as in the paper."""
    return ((n - 1) / 2.0, (n - 1) / 2.0)


def area_for(n: int) -> float:
    """Side of the start square: the paper's text says an N x N m area with the leader at
    ((N-1)/2, (N-1)/2), its centre; its figure shows 11 robots in 30 m x 30 m. So 30 m (the
    figure) up to N = 30 and N m (the text) above: for N = 51 the leader starts in the
    middle of a 51 m square, not near a corner of a 30 m one (which put 49 of 50 followers
    on one wing, docs/method.md)."""
    return max(AREA_M, float(n))


def place(
    n: int,
    rng: np.random.Generator,
    area_m: float | None = None,
    range_m: float = 10.0,
    min_gap_m: float = MIN_START_GAP_M,
    absent: tuple[int, ...] = (),
) -> np.ndarray:
    """(n, 3) start poses: robot 0 is the leader at ((n-1)/2, (n-1)/2) heading +y, the others
    uniform in [0, area_m]^2 with uniform headings, at least min_gap_m apart, resampled until
    the sensing graph (range_m) is connected. Robots in `absent` (added later: a fault
    puts them down) are drawn too but need not connect: the graph of the others must.
    """
    if n < 1:
        raise ValueError(f"need at least one robot, got {n}")
    area_m = area_for(n) if area_m is None else area_m
    lx, ly = leader_start(n)
    for _ in range(MAX_ATTEMPTS):
        poses = np.zeros((n, 3))
        poses[0] = (lx, ly, math.pi / 2.0)
        k = 1
        tries = 0
        while k < n and tries < 100 * n:
            tries += 1
            p = rng.uniform(0.0, area_m, 2)
            if np.min(np.hypot(poses[:k, 0] - p[0], poses[:k, 1] - p[1])) >= min_gap_m:
                poses[k, :2] = p
                poses[k, 2] = rng.uniform(-math.pi, math.pi)
                k += 1
        if k == n and is_connected(np.delete(poses, list(absent), axis=0), range_m):
            return poses
    raise PlacementError(
        f"could not place {n} robots {min_gap_m} m apart with a connected sensing graph "
        f"in a {area_m} m square after {MAX_ATTEMPTS} attempts"
    )
