"""The optional slot-error filter (RobotConfig.error_filter): its prediction and its effect
on noise, on the Robot's own method (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.robot import Robot, RobotConfig


def robot(a: float) -> Robot:
    return Robot(1, RobotConfig(error_filter=a), 1, leader=False)


def test_prediction_follows_my_own_move_and_the_slots() -> None:
    """The prediction (a tiny weight on the measurement) is where the slot now is in my
    frame: it moved 0.1 s at its estimated velocity (in my previous frame), I drove 0.05 m
    forward and turned 0.1 rad. Checked against the slot-velocity estimator, which maps a
    current error back into the previous frame: the two must be inverses."""
    from agents.robot import SlotVelocityEstimator

    r = robot(1e-9)
    r.pid.v_prev = 0.5
    r.vel_est.vel = (0.2, -0.1)
    x, y, th = r._filtered((5.0, 5.0, 0.2), (1.0, 0.3, 0.3), 0.1)
    px, py = 1.0 + 0.02 - 0.05, 0.3 - 0.01
    c, s = math.cos(0.1), math.sin(0.1)
    assert x == pytest.approx(c * px + s * py, abs=1e-6)
    assert y == pytest.approx(-s * px + c * py, abs=1e-6)
    assert th == 0.2  # e_theta (headings) is never filtered
    est = SlotVelocityEstimator()
    est.update((1.0, 0.3, 0.3), 0.0, 0.5, 0.0, 0.1)
    est.update((x, y, 0.2), 0.0, 0.5, 0.1, 0.1)  # what the estimator infers from it
    a = 0.3  # its EMA weight on the first sample, from a zero start
    assert est.vel[0] / a == pytest.approx(c * 0.2 + s * -0.1, abs=1e-6)
    assert est.vel[1] / a == pytest.approx(-s * 0.2 + c * -0.1, abs=1e-6)


def test_filter_cuts_measurement_noise() -> None:
    """Still robot, still slot, 2 cm noise: the estimate's spread is about
    sqrt(a / (2 - a)) of the measurement's (an exponential filter), and unbiased."""
    rng = np.random.default_rng(5)
    r = robot(0.3)
    est = (0.7, 0.7, 0.0)
    xs = []
    for _ in range(4000):
        meas = (0.7 + rng.normal(0, 0.02), 0.7 + rng.normal(0, 0.02), 0.0)
        est = r._filtered(meas, est, 0.0)
        xs.append(est[0])
    sd = float(np.std(xs[100:]))
    assert sd == pytest.approx(0.02 * math.sqrt(0.3 / 1.7), rel=0.15)
    assert abs(float(np.mean(xs[100:])) - 0.7) < 0.003
    # the innovation spread estimates the measurement noise (plus the estimate's own spread)
    assert math.sqrt(r.noise_var) == pytest.approx(0.02 * math.sqrt(1 + 0.3 / 1.7), rel=0.2)
    # and sets the deadband at still slots: 3 spreads of the filtered error
    r.noise_var = 0.02**2
    assert r._deadband_m() == pytest.approx(3 * 0.02 * math.sqrt(0.3 / 1.7))


def test_default_is_no_filter_and_bad_weights_are_refused() -> None:
    assert RobotConfig().error_filter == 1.0
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="error filter must be in"):
            RobotConfig(error_filter=bad)
