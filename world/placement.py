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


PAPER_AREA_MAX_N = 52  # up to here the paper's N x N m square; beyond, DEGREE_MARGIN's rule
DEGREE_MARGIN = 2.0  # beyond: on average ln N + this many robots in sensing range of each


def leader_start(n: int, range_m: float = 10.0) -> tuple[float, float]:
    """The leader's start: ((N-1)/2, (N-1)/2), as in the paper, the centre of its N x N
    square; beyond PAPER_AREA_MAX_N the centre of the square of `area_for`."""
    if n <= PAPER_AREA_MAX_N:
        return ((n - 1) / 2.0, (n - 1) / 2.0)
    half = area_for(n, range_m) / 2.0
    return (half, half)


def area_for(n: int, range_m: float = 10.0) -> float:
    """Side of the start square (m). Up to PAPER_AREA_MAX_N robots the paper's: its text
    says an N x N m area with the leader at ((N-1)/2, (N-1)/2), its centre; its figure shows
    11 robots in 30 m x 30 m. So 30 m (the figure) up to N = 30 and N m (the text) above:
    for N = 51 the leader starts in the middle of a 51 m square, not near a corner of a
    30 m one (which put 49 of 50 followers on one wing, docs/method.md).

    An N x N square thins out as N grows (N / N^2 robots per m^2): from about 75 robots a
    random start is almost never connected. Beyond PAPER_AREA_MAX_N (where the two rules
    meet: 52.4 m for 52 robots) the side is the one that gives each robot on average
    ln N + DEGREE_MARGIN others within sensing range (pi r^2 N / side^2), the order at
    which a random geometric graph becomes connected: 93 m for 201 robots, 188 m for 1000,
    a start found in a few attempts (docs/method.md, "Start area")."""
    if n <= PAPER_AREA_MAX_N:
        return max(AREA_M, float(n))
    return range_m * math.sqrt(math.pi * n / (math.log(n) + DEGREE_MARGIN))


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
    area_m = area_for(n, range_m) if area_m is None else area_m
    lx, ly = leader_start(n, range_m)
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
