"""Eq. (3) desired pose, eq. (5) follower-frame error, and their sensing-only form."""

import math

from hypothesis import given
from hypothesis import strategies as st

from model.geometry import (
    LEFT,
    RIGHT,
    desired_pose,
    follower_frame_error,
    phi_d_for_side,
    relative_error,
)
from world.sensing import pairwise

angle = st.floats(-math.pi, math.pi, allow_nan=False)
coord = st.floats(-50, 50, allow_nan=False)


def test_desired_pose_by_hand() -> None:
    # leader at (5, 5) heading north; phi_d = +pi/4 (right wing): slot behind-right
    x, y, th = desired_pose((5.0, 5.0, math.pi / 2), 1.0, math.pi / 4)
    assert math.isclose(x, 5.0 + math.sqrt(0.5)) and math.isclose(y, 5.0 - math.sqrt(0.5))
    assert th == math.pi / 2
    assert phi_d_for_side(RIGHT) == math.pi / 4 and phi_d_for_side(LEFT) == -math.pi / 4


def test_follower_frame_error_by_hand() -> None:
    # desired (1, 1, pi/2), follower at origin heading pi/2: dX = 1, dY = 1
    # e_x = cos(pi/2) 1 + sin(pi/2) 1 = 1; e_y = -sin(pi/2) 1 + cos(pi/2) 1 = -1
    ex, ey, eth = follower_frame_error((1.0, 1.0, math.pi / 2), (0.0, 0.0, math.pi / 2))
    assert math.isclose(ex, 1.0) and math.isclose(ey, -1.0) and eth == 0.0


def test_heading_error_wraps() -> None:
    _, _, eth = follower_frame_error((0.0, 0.0, 3.0), (0.0, 0.0, -3.0))
    assert math.isclose(eth, 6.0 - 2 * math.pi)


@given(coord, coord, angle, coord, coord, angle, st.sampled_from([LEFT, RIGHT]))
def test_sensing_form_equals_world_form(xl, yl, tl, xf, yf, tf, side) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    if math.hypot(xl - xf, yl - yf) < 1e-3:
        return
    poses = np.array([[xf, yf, tf], [xl, yl, tl]])
    dist, bearing = pairwise(poses)
    phi = phi_d_for_side(side)
    world = follower_frame_error(desired_pose((xl, yl, tl), 1.0, phi), (xf, yf, tf))
    sensed = relative_error(float(dist[0, 1]), float(bearing[0, 1]), tl, tf, 1.0, phi)
    assert all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(world, sensed, strict=True))
