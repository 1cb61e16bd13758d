"""The Kalman target filter (agents.tracking, `--target-filter kalman`): pure logic, against
a target and a follower driven by the unicycle model in the test itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.tracking import TargetFilter
from model.kinematics import wrap_scalar

DT = 0.1


def drive(steps: int, rng: np.random.Generator, range_sd: float, bearing_sd: float,
          target_speed: object = 0.4, target_turn: float = 0.0, own_speed: float = 0.4,
          own_turn: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  TargetFilter]:
    """A follower at (0, 0) and a target 1 m ahead-left, both unicycles (the follower turns
    as the target does unless told); the follower filters its noisy detections of the
    target. Returns the raw and filtered position errors (m) of the target in the
    follower's frame, and the speed estimated, per step, and the filter."""
    own_turn = target_turn if own_turn is None else own_turn
    tf = TargetFilter(DT)
    me = np.array([0.0, 0.0, 0.0])
    tg = np.array([0.8, 0.6, 0.0])
    raw, filt, speeds = [], [], []
    prev_heading, prev_target_heading = me[2], tg[2]
    for k in range(steps):
        speed = target_speed(k) if callable(target_speed) else target_speed
        dx, dy = tg[0] - me[0], tg[1] - me[1]
        rho, brg = math.hypot(dx, dy), wrap_scalar(math.atan2(dy, dx) - me[2])
        zr, zb = rho + rng.normal(0, range_sd), brg + rng.normal(0, bearing_sd)
        if k:
            tf.own_move(own_speed, prev_heading)
        r, b = tf.update(zr, zb, me[2], prev_target_heading, range_sd, bearing_sd)
        truth = np.array([rho * math.cos(brg), rho * math.sin(brg)])
        raw.append(math.dist((zr * math.cos(zb), zr * math.sin(zb)), truth))
        filt.append(math.dist((r * math.cos(b), r * math.sin(b)), truth))
        speeds.append(tf.speed())
        prev_heading, prev_target_heading = me[2], tg[2]
        me = me + [own_speed * math.cos(me[2]) * DT, own_speed * math.sin(me[2]) * DT,
                   own_turn * DT]
        tg = tg + [speed * math.cos(tg[2]) * DT, speed * math.sin(tg[2]) * DT,
                   target_turn * DT]
    return np.array(raw), np.array(filt), np.array(speeds), tf


def test_noise_free_detections_pass_through() -> None:
    raw, filt, speeds, tf = drive(200, np.random.default_rng(1), 0.0, 0.0)
    assert filt.max() < 2e-3  # the floor of 0.1 mm on the spreads lets almost all through
    assert speeds[-1] == pytest.approx(0.4, abs=0.02)


@pytest.mark.parametrize("turn", [0.0, 0.5])
def test_noise_is_cut_several_times_and_the_speed_found(turn: float) -> None:
    """5 cm of range and 0.02 rad of bearing noise, the target at 0.4 m/s (straight, or
    turning at 0.5 rad/s, as a unicycle does): after a second, the filtered position is
    off by a fraction of the raw detection's error, and the speed (never broadcast) is
    estimated."""
    raw, filt, speeds, tf = drive(600, np.random.default_rng(2), 0.05, 0.02,
                                  target_turn=turn)
    assert filt[10:].mean() < 0.4 * raw[10:].mean()
    assert speeds[300:].mean() == pytest.approx(0.4, abs=0.03)
    assert tf.restarts == 0


def test_a_target_that_stops_is_followed_without_a_lasting_lag() -> None:
    """The target brakes from 0.4 m/s to a stop at 1 m/s^2 (faster than the process noise
    says): within 3 s of stopping the filtered position is as good as while it cruised."""
    def speed(k: int) -> float:
        return max(0.0, 0.4 - max(0, k - 100) * 0.1)

    raw, filt, speeds, tf = drive(300, np.random.default_rng(3), 0.05, 0.02,
                                  target_speed=speed, own_speed=0.0)
    cruise = filt[30:100].mean()
    assert filt[135:].mean() < 1.5 * cruise
    assert abs(speeds[135:].mean()) < 0.03


def test_a_jump_restarts_the_filter() -> None:
    """A detection many spreads from where the target could be (another robot took its
    place, a fault teleported it) starts the filter afresh instead of averaging."""
    tf = TargetFilter(DT)
    for _ in range(20):
        tf.update(1.0, 0.5, 0.0, 0.0, 0.05, 0.02)
    r, b = tf.update(3.0, -0.5, 0.0, 0.0, 0.05, 0.02)
    assert tf.restarts == 1
    assert (r, b) == pytest.approx((3.0, -0.5), abs=1e-9)


def test_each_mode_has_its_filter_and_a_bad_one_is_one_line() -> None:
    from agents.config import robot_config
    from model.spec import RunSpec, SpecError, spec_for

    assert not robot_config(spec_for(3, 10, 1)).kalman  # the paper's method: unchanged
    assert robot_config(spec_for(3, 10, 1, mode="robust")).kalman
    ema = spec_for(3, 10, 1, mode="robust", target_filter="ema")
    assert not robot_config(ema).kalman and "target_filter" not in ema.describe()
    assert spec_for(3, 10, 1, mode="robust").describe()["target_filter"] == "kalman"
    d = spec_for(3, 10, 1).to_dict()
    d["control"]["target_filter"] = "median"
    with pytest.raises(SpecError, match="control.target_filter"):
        RunSpec.from_dict(d)


def test_a_dropped_detection_is_predicted_not_lost() -> None:
    """Kalman mode: my target's detection missing for a tick (its broadcast still heard),
    the robot keeps its target where the filter predicts it; after DET_HOLD_TICKS misses
    in a row it lets go. Anti-collision keeps clear of a neighbour missed for a tick."""
    from agents.config import robot_config
    from agents.formation import Seen
    from agents.robot import DET_HOLD_TICKS, Robot
    from model.spec import spec_for

    r = Robot(1, robot_config(spec_for(3, 10, 1, mode="robust")), 1, leader=False)
    bc = {"heading": 0.0}
    r.target, r.last_heading = 7, 0.0
    r.bc_heard[7] = (0, bc)
    r.tick = 0
    r._filter_target(1.0, 0.3, 0.0, 0.0, True)
    r._held_neighbours([Seen(7, 1.0, 0.3, bc), Seen(8, 0.6, -1.0, None)], 0.0)
    for k in range(1, DET_HOLD_TICKS + 2):
        r.tick = k
        held = r._held_target([], 0.0)
        if k <= DET_HOLD_TICKS:
            assert held is not None and held.id == 7
            assert (held.range_m, held.bearing_rad) == pytest.approx((1.0, 0.3), abs=0.02)
            r.det_held += 1
        else:
            assert held is None  # held long enough: the target is let go
    r2 = Robot(1, robot_config(spec_for(3, 10, 1, mode="robust")), 1, leader=False)
    r2.tick = 0
    r2._held_neighbours([Seen(8, 0.6, -1.0, None)], 0.0)
    r2.tick = 1
    assert r2._held_neighbours([], 0.0) == [pytest.approx((0.6, -1.0))]
