"""Range-and-bearing sensing and initial placement."""

import math

import numpy as np
import pytest

from world.placement import place
from world.sensing import SensorConfig, detections, is_connected, min_separation


def test_range_and_bearing_by_hand() -> None:
    poses = np.array([[0.0, 0.0, math.pi / 2], [3.0, 0.0, 0.0], [0.0, 11.0, 0.0]])
    det = detections(poses, [0, 1, 2], SensorConfig())
    assert [d[0] for d in det[0]] == [1]  # robot 2 is 11 m away: out of range
    _, r, b = det[0][0]
    assert math.isclose(r, 3.0) and math.isclose(b, -math.pi / 2)  # to the right
    assert [d[0] for d in det[1]] == [0]


def test_field_of_view_limit() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    det = detections(poses, [0, 1, 2], SensorConfig(fov_rad=math.pi / 2))
    assert [d[0] for d in det[0]] == [1]  # the robot behind is outside a 90-degree cone


def test_noise_is_seeded() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    cfg = SensorConfig(range_noise_m=0.1, bearing_noise_rad=0.05)
    a = detections(poses, [0, 1], cfg, np.random.default_rng(5))
    b = detections(poses, [0, 1], cfg, np.random.default_rng(5))
    assert a == b and a[0][0][1] != math.sqrt(2)
    with pytest.raises(ValueError):
        detections(poses, [0, 1], cfg, None)


@pytest.mark.parametrize("n", [1, 5, 11, 51])
def test_placement(n: int) -> None:
    poses = place(n, np.random.default_rng(n))
    assert np.allclose(poses[0, :2], [(n - 1) / 2, (n - 1) / 2])
    assert min_separation(poses) >= 1.0
    assert is_connected(poses, 10.0)
    side = max(30.0, n)  # the paper's figure (30 m) up to N = 30, its text (N m) above
    assert np.all(poses[1:, :2] >= 0) and np.all(poses[1:, :2] <= side)
    if n == 51:  # the leader starts in the middle: followers on both sides of it
        assert 0.3 < np.mean(poses[1:, 0] < poses[0, 0]) < 0.7


@pytest.mark.parametrize("n", [2, 21, 47, 48, 101, 201])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_grid_sensing_equals_all_pairs(n: int, seed: int) -> None:
    """Candidate pairs from the grid give bit for bit the detections, order and noise draws
    of the all-pairs reference (placed swarms, scattered ones, absent bodies, a cone)."""
    from world.sensing import detections_all_pairs

    r = np.random.default_rng(seed)
    poses = place(n, r, None, 10.0) if seed % 2 else np.column_stack(
        [r.uniform(-30, 30, (n, 2)), r.uniform(-4, 4, n)])
    present = r.random(n) > 0.2 if seed < 2 else None
    for cfg in (SensorConfig(), SensorConfig(fov_rad=2.0, range_noise_m=0.1,
                                             bearing_noise_rad=0.05)):
        fast = detections(poses, list(range(n)), cfg, np.random.default_rng(7), present)
        ref = detections_all_pairs(poses, list(range(n)), cfg, np.random.default_rng(7), present)
        assert fast == ref


@pytest.mark.parametrize("n", [2, 47, 48, 101, 201])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_grid_min_separation_equals_all_pairs(n: int, seed: int) -> None:
    """The grid's minimum separation is the all-pairs one bit for bit: placed swarms,
    scattered ones, absent bodies, and a sparse swarm whose closest pair is out of range."""
    from world.sensing import min_separation_all_pairs

    r = np.random.default_rng(seed)
    poses = place(n, r, None, 10.0) if seed % 2 else np.column_stack(
        [r.uniform(-30, 30, (n, 2)), r.uniform(-4, 4, n)])
    present = r.random(n) > 0.2 if seed < 2 else None
    sparse = poses.copy()
    sparse[:, :2] *= 50.0
    line = np.column_stack([20.0 * np.arange(n) + r.uniform(0, 1, n), np.zeros(n),
                            np.zeros(n)])  # every pair beyond the sensor range: the fallback
    for p in (poses, sparse, line):
        assert min_separation(p, present) == min_separation_all_pairs(p, present)
    assert min_separation(line) == min_separation_all_pairs(line) > 10.0
