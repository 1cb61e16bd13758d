"""Range-and-bearing sensing: who each robot detects, eq. (2) of the paper read backwards.

`detections` returns, per robot, the robots within the sensor range as (id, range m,
bearing rad in the robot's own frame), optionally noisy and limited to a field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.kinematics import wrap_angle

SENSOR_RANGE_M = 10.0  # paper, section V.A


@dataclass(frozen=True)
class SensorConfig:
    """Range-and-bearing sensor model.

    fov_rad is the full opening angle centred on the heading; 2*pi (the default) is a
    360-degree sensor (REFERENCE.md s.2 explains why a pi/2 cone is a poor default).
    """

    range_m: float = SENSOR_RANGE_M
    fov_rad: float = 2.0 * math.pi
    range_noise_m: float = 0.0
    bearing_noise_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (self.range_m > 0 and math.isfinite(self.range_m)):
            raise ValueError(f"sensor range must be positive and finite, got {self.range_m}")
        if not (0 < self.fov_rad <= 2.0 * math.pi):
            raise ValueError(f"field of view must be in (0, 2*pi], got {self.fov_rad}")
        if self.range_noise_m < 0 or self.bearing_noise_rad < 0:
            raise ValueError("noise standard deviations must be >= 0")


Detection = tuple[int, float, float]  # (robot id, range m, bearing rad)


def pairwise(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (N, N) and bearings (N, N): bearing[i, j] of robot j in robot i's frame."""
    dx = poses[None, :, 0] - poses[:, None, 0]
    dy = poses[None, :, 1] - poses[:, None, 1]
    dist = np.hypot(dx, dy)
    bearing = wrap_angle(np.arctan2(dy, dx) - poses[:, None, 2])
    return dist, np.asarray(bearing)


def visible_mask(dist: np.ndarray, bearing: np.ndarray, cfg: SensorConfig) -> np.ndarray:
    """(N, N) bool: robot i senses robot j (in range, in field of view, not itself)."""
    mask = dist <= cfg.range_m
    np.fill_diagonal(mask, False)
    if cfg.fov_rad < 2.0 * math.pi:
        mask &= np.abs(bearing) <= cfg.fov_rad / 2.0
    return mask


GRID_MIN_ROBOTS = 48  # from this many robots candidate pairs come from a grid, not all pairs


def detections(
    poses: np.ndarray,
    ids: list[int],
    cfg: SensorConfig,
    rng: np.random.Generator | None = None,
    present: np.ndarray | None = None,
) -> list[list[Detection]]:
    """For each robot i, the detections of the robots it senses, sorted by id.

    `present` masks bodies that exist in the world (absent ones are neither seen nor see).
    Noise, when configured, is Gaussian and drawn from `rng` in a fixed order (row-major
    over the visible pairs), so a seed reproduces it. Noisy ranges are clipped at 0.
    Ranges and bearings are computed only for candidate pairs (a grid of cells one sensor
    range wide for many robots, O(N) pairs instead of N^2) with the same element-wise
    arithmetic as `detections_all_pairs`, so the result and the noise draws are the same.
    """
    n = len(poses)
    rows, cols = candidate_pairs(poses, cfg.range_m, present)
    dx = poses[cols, 0] - poses[rows, 0]
    dy = poses[cols, 1] - poses[rows, 1]
    dist = np.hypot(dx, dy)
    keep = dist <= cfg.range_m
    bearing = np.asarray(wrap_angle(np.arctan2(dy, dx) - poses[rows, 2]))
    if cfg.fov_rad < 2.0 * math.pi:
        keep &= np.abs(bearing) <= cfg.fov_rad / 2.0
    rows, cols, dist, bearing = rows[keep], cols[keep], dist[keep], bearing[keep]
    if cfg.range_noise_m > 0 or cfg.bearing_noise_rad > 0:
        if rng is None:
            raise ValueError("a random generator is required for noisy sensing")
        k = rows.size
        dist = np.maximum(dist + rng.normal(0.0, cfg.range_noise_m, k), 0.0)
        bearing = np.asarray(wrap_angle(bearing + rng.normal(0.0, cfg.bearing_noise_rad, k)))
    flat = list(zip(np.asarray(ids)[cols].tolist(), dist.tolist(), bearing.tolist(),
                    strict=True))
    ends = np.cumsum(np.bincount(rows, minlength=n)).tolist()
    return [flat[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def candidate_pairs(poses: np.ndarray, range_m: float, present: np.ndarray | None = None,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols): every ordered pair (i, j), i != j, both present, that may be within
    range_m, sorted row-major. Few robots (or non-finite poses): all pairs; many: the pairs
    in the same or adjacent cells of a grid of range_m cells (any pair within range_m is)."""
    n = len(poses)
    ok = np.ones(n, dtype=bool) if present is None else present.astype(bool)
    idx = np.flatnonzero(ok)
    xy = poses[idx, :2]
    if n < GRID_MIN_ROBOTS or not np.isfinite(xy).all():
        rows = np.repeat(idx, len(idx))
        cols = np.tile(idx, len(idx))
    else:
        cell = np.floor(xy / range_m).astype(np.int64)
        cell -= cell.min(axis=0) - 1  # >= 1, so neighbours are >= 0
        width = int(cell[:, 1].max()) + 2
        key = cell[:, 0] * width + cell[:, 1]
        order = np.argsort(key, kind="stable")
        sk = key[order]
        rs, cs = [], []
        for ox in (-1, 0, 1):
            for oy in (-1, 0, 1):
                lo = np.searchsorted(sk, key + ox * width + oy, "left")
                hi = np.searchsorted(sk, key + ox * width + oy, "right")
                cnt = hi - lo
                first = np.cumsum(cnt) - cnt  # where each robot's block starts
                pos = np.arange(int(cnt.sum())) - np.repeat(first - lo, cnt)
                rs.append(np.repeat(idx, cnt))
                cs.append(idx[order[pos]])
        pair = np.sort(np.concatenate(rs) * n + np.concatenate(cs))
        rows, cols = pair // n, pair % n
    off = rows != cols
    return rows[off], cols[off]


def detections_all_pairs(
    poses: np.ndarray,
    ids: list[int],
    cfg: SensorConfig,
    rng: np.random.Generator | None = None,
    present: np.ndarray | None = None,
) -> list[list[Detection]]:
    """The reference `detections`: all N x N pairs (tests compare the two bit for bit).

    `present` masks bodies that exist in the world (absent ones are neither seen nor see).
    Noise, when configured, is Gaussian and drawn from `rng` in a fixed order (row-major
    over the visible pairs), so a seed reproduces it. Noisy ranges are clipped at 0.
    """
    dist, bearing = pairwise(poses)
    mask = visible_mask(dist, bearing, cfg)
    if present is not None:
        mask &= present[None, :] & present[:, None]
    noisy = cfg.range_noise_m > 0 or cfg.bearing_noise_rad > 0
    if noisy:
        if rng is None:
            raise ValueError("a random generator is required for noisy sensing")
        idx = np.nonzero(mask)
        n = idx[0].size
        dist = dist.copy()
        bearing = bearing.copy()
        dist[idx] = np.maximum(dist[idx] + rng.normal(0.0, cfg.range_noise_m, n), 0.0)
        bearing[idx] = wrap_angle(bearing[idx] + rng.normal(0.0, cfg.bearing_noise_rad, n))
    out: list[list[Detection]] = []
    for i in range(len(ids)):
        js = np.flatnonzero(mask[i])
        out.append([(ids[j], float(dist[i, j]), float(bearing[i, j])) for j in js])
    return out


def min_separation(poses: np.ndarray, present: np.ndarray | None = None) -> float:
    """Smallest distance between two (present) robots; inf for fewer than two. From
    GRID_MIN_ROBOTS on, the pairs come from the sensing grid (`candidate_pairs`): it holds
    every pair within SENSOR_RANGE_M, so a minimum within that range is the minimum over all
    pairs, computed with the same arithmetic (`min_separation_all_pairs` otherwise)."""
    p = poses if present is None else poses[present]
    if len(p) >= GRID_MIN_ROBOTS and np.isfinite(p[:, :2]).all():
        rows, cols = candidate_pairs(p, SENSOR_RANGE_M)
        if rows.size:
            d = float(np.hypot(p[cols, 0] - p[rows, 0], p[cols, 1] - p[rows, 1]).min())
            if d <= SENSOR_RANGE_M:
                return d
    return min_separation_all_pairs(p)


def min_separation_all_pairs(poses: np.ndarray, present: np.ndarray | None = None) -> float:
    """The reference `min_separation`: all N x N pairs."""
    p = poses if present is None else poses[present]
    if len(p) < 2:
        return math.inf
    dist, _ = pairwise(p)
    np.fill_diagonal(dist, np.inf)
    return float(dist.min())


def is_connected(poses: np.ndarray, range_m: float) -> bool:
    """True if the undirected graph 'within range_m' over all robots is connected."""
    n = len(poses)
    if n <= 1:
        return True
    dist, _ = pairwise(poses)
    adj = dist <= range_m
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    frontier = [0]
    while frontier:
        i = frontier.pop()
        new = np.flatnonzero(adj[i] & ~seen)
        seen[new] = True
        frontier.extend(new.tolist())
    return bool(seen.all())
