"""Eq. (1) with saturation, angle wrapping: hand-computed values and invariants."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from model.kinematics import Limits, saturate, step, wrap_angle, wrap_scalar

finite = st.floats(-1e6, 1e6, allow_nan=False)


def test_step_by_hand() -> None:
    poses = np.array([[1.0, 2.0, math.pi / 2]])
    out = step(poses, np.array([[0.4, 1.0]]), 0.1, Limits())
    # x += 0.4 cos(pi/2) 0.1 = 0; y += 0.4 * 1 * 0.1 = 0.04; theta += 0.1
    assert np.allclose(out, [[1.0, 2.04, math.pi / 2 + 0.1]], atol=1e-12)


def test_step_saturates_speed_and_turn() -> None:
    poses = np.zeros((3, 3))
    cmds = np.array([[2.0, 5.0], [-1.0, -5.0], [np.nan, 0.3]])
    out = step(poses, cmds, 0.1, Limits(0.5, 2.0))
    assert np.allclose(out[0], [0.05, 0.0, 0.2])  # v clipped to 0.5, w to 2
    assert np.allclose(out[1], [0.0, 0.0, -0.2])  # no reverse: v clipped to 0
    assert np.allclose(out[2], [0.0, 0.0, 0.03])  # NaN speed means stop


def test_wrap_by_hand() -> None:
    assert wrap_scalar(math.pi) == -math.pi
    assert math.isclose(wrap_scalar(3 * math.pi / 2), -math.pi / 2)
    assert math.isclose(float(wrap_angle(-3 * math.pi / 2)), math.pi / 2)


@given(finite)
def test_wrap_in_range(a: float) -> None:
    for w in (wrap_scalar(a), float(wrap_angle(a))):
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-6)


@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=20))
def test_limits_held(cmds: list[tuple[float, float]]) -> None:
    lim = Limits(0.5, 2.0)
    u = saturate(np.array(cmds), lim)
    assert np.all(u[:, 0] >= 0) and np.all(u[:, 0] <= 0.5)
    assert np.all(np.abs(u[:, 1]) <= 2.0)
    out = step(np.zeros((len(cmds), 3)), np.array(cmds), 0.1, lim)
    assert np.all(np.hypot(out[:, 0], out[:, 1]) <= 0.05 + 1e-12)
    assert np.all((out[:, 2] >= -math.pi) & (out[:, 2] < math.pi))
