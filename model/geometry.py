"""Desired pose (eq. 3), world-frame error (eq. 4) and follower-frame error (eq. 5).

Two forms of the same maths: `desired_pose`/`follower_frame_error` take world-frame poses
(used by the world to score ground truth), `relative_error` takes what a robot senses
(range, bearing, broadcast heading, own compass heading) and never needs a global position.
"""

from __future__ import annotations

import math

from model.kinematics import wrap_scalar

L_D_M = 1.0  # desired distance to the robot followed, paper section V.A
PHI_D_RAD = math.pi / 4.0  # desired bearing magnitude, paper section V.A

# Side convention (docs/method.md): side +1 = LEFT wing, -1 = RIGHT wing, 0 = none.
# Eq. (3) as written with +pi/4 puts the slot behind-RIGHT of the robot followed, so the
# right wing uses phi_d = +pi/4 and the left wing phi_d = -pi/4.
LEFT = 1
RIGHT = -1
NO_SIDE = 0


def phi_d_for_side(side: int) -> float:
    """phi_d of eq. (3) for a wing: +pi/4 for the right wing, -pi/4 for the left wing."""
    if side == RIGHT:
        return PHI_D_RAD
    if side == LEFT:
        return -PHI_D_RAD
    raise ValueError(f"no desired bearing for side {side}")


def desired_pose(
    leader_pose: tuple[float, float, float], l_d: float, phi_d: float
) -> tuple[float, float, float]:
    """Eq. (3): x_d = x_l - l_d cos(th_l + phi_d), y_d = y_l - l_d sin(th_l + phi_d),
    th_d = th_l."""
    x_l, y_l, th_l = leader_pose
    return (x_l - l_d * math.cos(th_l + phi_d), y_l - l_d * math.sin(th_l + phi_d), th_l)


def follower_frame_error(
    desired: tuple[float, float, float], follower: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Eqs. (4)-(5): (x_d - x_f, y_d - y_f, th_d - th_f) rotated into the follower frame.

    e_theta is wrapped to [-pi, pi) so a heading error never reads as a full turn.
    """
    dx = desired[0] - follower[0]
    dy = desired[1] - follower[1]
    c, s = math.cos(follower[2]), math.sin(follower[2])
    return (c * dx + s * dy, -s * dx + c * dy, wrap_scalar(desired[2] - follower[2]))


def relative_error(
    range_m: float,
    bearing_rad: float,
    target_heading: float,
    own_heading: float,
    l_d: float,
    phi_d: float,
) -> tuple[float, float, float]:
    """Eq. (5) computed from sensing only.

    The target sits at (l cos(phi), l sin(phi)) in the follower frame (eq. 2); the slot of
    eq. (3) is that point minus l_d (cos, sin)(th_l - th_f + phi_d). Equal to
    `follower_frame_error(desired_pose(...), ...)` for exact measurements (tested).
    """
    rel = target_heading - own_heading
    e_x = range_m * math.cos(bearing_rad) - l_d * math.cos(rel + phi_d)
    e_y = range_m * math.sin(bearing_rad) - l_d * math.sin(rel + phi_d)
    return (e_x, e_y, wrap_scalar(rel))
