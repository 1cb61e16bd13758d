"""A Kalman filter of one tracked neighbour, for noisy range and bearing sensing (pure logic).

`--target-filter kalman` (docs/robust.md): instead of smoothing the slot error with a fixed
weight (`--error-filter`), a follower filters its target's position with a model of what
the target is: a unicycle, which moves along its own heading. The heading comes in the
target's broadcast (noise-free, the paper's information); the speed does not (the paper's
premise: no velocity is broadcast), so the filter estimates it. The state, in the
follower's odometry frame (its own moves integrated from its applied commands and its
compass), is the target's position and speed:

    X' = X + s cos(h) dt,  Y' = Y + s sin(h) dt,  s' = s + (speed noise)

with h the target's heading over the step (its last broadcast). The model is linear in the
state, so this is a plain Kalman filter with a time-varying transition. A target cannot move
sideways to its heading, so the filter removes lateral noise almost entirely and longitudinal
noise through the speed estimate, without the lag of a heavy exponential average.

The measurement noise is the sensor's (range and bearing spreads, estimated by the robot from
second differences over all its neighbours), laid along and across the line of sight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.kinematics import wrap_scalar

SPEED_ACC_MPS2 = 0.3  # the target's speed changes by up to ~this per second (process noise)
POS_NOISE_M = 0.002  # per step, what the unicycle model leaves out (slip, a stale heading)
INIT_SPEED_SD_MPS = 0.5  # prior spread of a new target's speed (any speed in [0, v_max])
GATE_SIGMAS = 6.0  # an innovation this many spreads off re-starts the filter (target jumped)
NIS_EMA = 0.2  # weight of a new normalised innovation in its running mean (2 expected)
MANEUVER_NIS = 3.0  # above this running mean the target manoeuvres (starts, stops): the
MANEUVER_GAIN = 5.0  # speed's process noise is this many times larger until it calms down


@dataclass
class TargetFilter:
    """One target's position (odometry frame) and speed, with their covariance."""

    dt_s: float
    x: np.ndarray | None = None  # (X, Y, s)
    p: np.ndarray | None = None  # 3 x 3
    ox: float = 0.0  # the follower's own odometry position
    oy: float = 0.0
    restarts: int = 0
    nis: float = 2.0  # running mean of the normalised innovation squared

    def reset(self) -> None:
        self.x = self.p = None

    @property
    def ready(self) -> bool:
        return self.x is not None

    def own_move(self, v: float, heading: float) -> None:
        """The follower moved at v along `heading` (its heading over the last step)."""
        self.ox += v * math.cos(heading) * self.dt_s
        self.oy += v * math.sin(heading) * self.dt_s

    def spread_m(self) -> float:
        """Spread of the filtered position, per axis (sqrt of half the covariance's trace)."""
        if self.p is None:
            return 0.0
        return math.sqrt(max(0.0, 0.5 * (self.p[0, 0] + self.p[1, 1])))

    def speed(self) -> float:
        return 0.0 if self.x is None else float(self.x[2])

    def predict(self, heading: float, target_heading: float) -> tuple[float, float]:
        """No detection this tick (a dropout): the target moved on along `target_heading`
        at the speed estimated; its (range, bearing) from my compass `heading`."""
        self.x, self.p = self._propagated(target_heading, SPEED_ACC_MPS2)
        return self._seen_from(heading)

    def update(self, range_m: float, bearing_rad: float, heading: float, target_heading: float,
               range_sd: float, bearing_sd: float) -> tuple[float, float]:
        """Predict the target over one step along `target_heading` (its heading over that
        step), correct it with this tick's detection (range, bearing in the follower's frame
        at its compass `heading`), and return the filtered (range, bearing)."""
        los = heading + bearing_rad
        zx = self.ox + range_m * math.cos(los)
        zy = self.oy + range_m * math.sin(los)
        c, s = math.cos(los), math.sin(los)
        sr2 = max(range_sd, 1e-4) ** 2
        sb2 = max(range_m * bearing_sd, 1e-4) ** 2
        r = np.array([[c * c * sr2 + s * s * sb2, c * s * (sr2 - sb2)],
                      [c * s * (sr2 - sb2), s * s * sr2 + c * c * sb2]])
        if self.x is None or self.p is None:
            self._start(zx, zy, r)
        else:
            acc = SPEED_ACC_MPS2 * (MANEUVER_GAIN if self.nis > MANEUVER_NIS else 1.0)
            x, p = self._propagated(target_heading, acc)
            innov = np.array([zx - x[0], zy - x[1]])
            sm = p[:2, :2] + r
            sinv = np.linalg.inv(sm)
            nis = float(innov @ sinv @ innov)
            self.nis += NIS_EMA * (min(nis, 50.0) - self.nis)
            if nis > GATE_SIGMAS ** 2:
                self.restarts += 1  # the target is not where it could be: start afresh
                self._start(zx, zy, r)
            else:
                k = p[:, :2] @ sinv
                self.x = x + k @ innov
                self.p = (np.eye(3) - k @ np.eye(2, 3)) @ p
                self.p = 0.5 * (self.p + self.p.T)
        return self._seen_from(heading)

    def _propagated(self, target_heading: float, acc: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance one step on: the target along `target_heading` at its
        estimated speed, which may change by `acc` (m/s^2) meanwhile."""
        assert self.x is not None and self.p is not None
        dt = self.dt_s
        ch, sh = math.cos(target_heading), math.sin(target_heading)
        f = np.array([[1.0, 0.0, ch * dt], [0.0, 1.0, sh * dt], [0.0, 0.0, 1.0]])
        q = np.diag([POS_NOISE_M ** 2, POS_NOISE_M ** 2, (acc * dt) ** 2])
        return f @ self.x, f @ self.p @ f.T + q

    def _seen_from(self, heading: float) -> tuple[float, float]:
        """The filtered target as (range, bearing) from me, at my compass `heading`."""
        assert self.x is not None
        dx, dy = float(self.x[0]) - self.ox, float(self.x[1]) - self.oy
        return math.hypot(dx, dy), wrap_scalar(math.atan2(dy, dx) - heading)

    def _start(self, zx: float, zy: float, r: np.ndarray) -> None:
        self.nis = 2.0
        self.x = np.array([zx, zy, 0.0])
        p = np.zeros((3, 3))
        p[:2, :2] = r
        p[2, 2] = INIT_SPEED_SD_MPS ** 2
        self.p = p
