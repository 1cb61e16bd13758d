"""Online tuning of the 9 PID gains by BSO-OS, and how a candidate is evaluated.

Evaluation (docs/method.md, REFERENCE.md s.2 option (b) with its trap avoided): a candidate's
fitness is the tracking cost of a short rollout of the robot's own unicycle model, driven by
the incremental PID with that candidate's gains, from the robot's *current* controller state,
against a slot that keeps moving with the velocity the robot has estimated from its own
odometry and its detections (a static-target model is the trap: it rewards gains that stop
the robot). A second rollout from the same state plus a standard disturbance keeps the
fitness informative once the error is ~0, so gains do not drift on ties. The whole
population is re-scored with the candidate on every step (one batched rollout), so no stored
fitness goes stale. Gains live normalised in [0, 1]^9 and are scaled to `GainBounds`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agents.bso import BsoConfig, BsoOs
from agents.pso import Pso, PsoConfig, RandomSearch

# Gain bounds [kp, ki, kd] for x, y, theta; ki and kd are per control step (incremental form).
# Wide enough that the tuner's choices (docs/comparison.md) sit inside, not on, the bounds.
DEFAULT_GAIN_LOWER = (0.0,) * 9
DEFAULT_GAIN_UPPER = (3.0, 0.4, 2.0, 5.0, 0.4, 4.0, 5.0, 0.4, 4.0)


@dataclass(frozen=True)
class GainBounds:
    lower: tuple[float, ...] = DEFAULT_GAIN_LOWER
    upper: tuple[float, ...] = DEFAULT_GAIN_UPPER

    def scale(self, unit: np.ndarray) -> np.ndarray:
        """Map normalised gains in [0, 1] (any leading shape, last axis 9) to gains."""
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        return lo + np.asarray(unit) * (hi - lo)


@dataclass(frozen=True)
class TunerConfig:
    """Online BSO-OS tuner options (defaults and their reasons: docs/method.md)."""

    population: int = 20
    perc_e: float = 0.1
    p_e: float = 0.2
    p_one: float = 0.8
    p_disrupt: float = 0.1
    period_T: float = 200.0  # steps of one step-size cycle (eq. 18 with t modulo T)
    slope_k: float = 20.0  # logsig slope, scaled with T (T/10) so each cycle decays
    step_scale: float = 0.2  # xi in normalised-gain units
    horizon_steps: int = 20  # rollout length (2 s at dt = 0.1 s); 1 s is too short (method.md)
    update_every: int = 6  # control steps per tuning update ...
    candidates_per_update: int = 6  # ... each scoring this many candidates: one per step
    theta_weight: float = 0.1  # weight of e_theta^2 against e_x^2 + e_y^2 (m^2 per rad^2)
    velocity_weight: float = 0.5  # weight of |v_robot - v_slot|^2 (s^2): damps stop-and-go
    disturbance: tuple[float, float, float] = (0.2, 0.2, 0.2)  # m, m, rad
    disturbance_weight: float = 0.3
    switch_margin: float = 0.1  # BSO's best replaces the gains in use when 10 % better
    bounds: GainBounds = field(default_factory=GainBounds)
    # --control robust: weight of a third rollout in which the PID sees its error plus
    # measurement noise of the spread the robot estimated (TrackState.noise_sd), the same
    # draws for every candidate of one update: a candidate that amplifies noise scores worse
    # (0: off, the paper's evaluation)
    noise_weight: float = 0.0

    def bso_config(self) -> BsoConfig:
        return BsoConfig(
            population=self.population, perc_e=self.perc_e, p_e=self.p_e, p_one=self.p_one,
            p_disrupt=self.p_disrupt, slope_k=self.slope_k, horizon_T=self.period_T,
            cyclic=True, step_scale=self.step_scale, generation_size=1,
        )


@dataclass(frozen=True)
class TrackState:
    """What the rollout starts from, all in the follower frame at step k."""

    e: tuple[float, float, float]  # e(k)
    e1: tuple[float, float, float]  # e(k-1)
    e2: tuple[float, float, float]  # e(k-2)
    v_prev: float
    w_prev: float
    slot_vel: tuple[float, float]  # estimated slot velocity (m/s) in the follower frame
    slot_turn: float  # estimated slot turn rate (rad/s)
    noise_sd: float = 0.0  # estimated spread of the measured e_x, e_y (m); robust mode only


def rollout_cost(
    gains: np.ndarray,
    st: TrackState,
    dt_s: float,
    v_max: float,
    w_max: float,
    horizon: int,
    theta_weight: float,
    offset: np.ndarray | None = None,
    velocity_weight: float = 0.0,
    meas_noise: np.ndarray | None = None,
) -> np.ndarray:
    """Mean tracking cost of `horizon` steps of eqs. (1) + (11)-(14) per gain row.

    gains: (c, 9). offset: (c, 3) constant slot offsets (a disturbance), or None.
    meas_noise: (horizon + 2, 3) noise added to what the PID sees of e(k-2) .. e(k+H-1)
    (the same for every row; the cost is still scored on the noise-free error), or None.
    Positions are complex numbers (x + iy) in the frame of the follower at step k. The PID
    increment is written as A e(k) + B e(k-1) + C e(k-2) with A = kp + ki + kd,
    B = -(kp + 2 kd), C = kd: the same sum as eq. (11), fewer array operations.
    """
    c = gains.shape[0]
    off = np.zeros((3, c)) if offset is None else offset.T
    E = np.asarray(st.e)[:, None] + off  # (3, c)
    E1 = np.asarray(st.e1)[:, None] + off
    E2 = np.asarray(st.e2)[:, None] + off
    Kp, Ki, Kd = gains[:, 0::3].T, gains[:, 1::3].T, gains[:, 2::3].T  # (3, c) each
    A, B, C = Kp + Ki + Kd, -(Kp + 2.0 * Kd), Kd
    t = dt_s * np.arange(1, horizon + 1)[:, None]  # (H, 1)
    slot = (E[0] + 1j * E[1])[None, :] + (st.slot_vel[0] + 1j * st.slot_vel[1]) * t
    slot_th = E[2][None, :] + st.slot_turn * t
    z = np.zeros(c, dtype=complex)
    h = np.ones(c, dtype=complex)  # exp(i theta), theta = 0 at step k
    th = np.zeros(c)
    v = np.full(c, st.v_prev)
    w = np.full(c, st.w_prev)
    hist = np.empty((horizon, 3, c))  # e(k+1) .. e(k+H)
    vel_err = np.zeros(c)  # sum of |robot velocity - slot velocity|^2
    slot_v = st.slot_vel[0] + 1j * st.slot_vel[1]
    for j in range(horizon):
        if meas_noise is None:
            U = A * E + B * E1 + C * E2
        else:
            n2, n1, n0 = meas_noise[j], meas_noise[j + 1], meas_noise[j + 2]
            U = A * (E + n0[:, None]) + B * (E1 + n1[:, None]) + C * (E2 + n2[:, None])
        v = np.minimum(np.maximum(v + U[0], 0.0), v_max)
        w = np.minimum(np.maximum(w + U[1] + U[2], -w_max), w_max)
        step = v * h
        z += step * dt_s
        if velocity_weight:
            dv = step - slot_v
            vel_err += dv.real * dv.real + dv.imag * dv.imag
        th += w * dt_s
        h = np.exp(1j * th)
        err = (slot[j] - z) * h.conj()
        E2, E1, E = E1, E, hist[j]
        E[0] = err.real
        E[1] = err.imag
        E[2] = slot_th[j] - th
    sq = hist * hist
    cost = (sq[:, 0] + sq[:, 1] + theta_weight * sq[:, 2]).mean(axis=0)
    return cost + (velocity_weight / horizon) * vel_err if velocity_weight else cost


OPTIMIZERS = ("bso", "pso", "random")  # the paper's, and two baselines (agents.pso)


def make_optimizer(cfg: TunerConfig, method: str,
                   rng: np.random.Generator) -> BsoOs | Pso | RandomSearch:
    """The online optimizer over normalised gains; the baselines get BSO-OS's population
    and step scale, so the tuner gives each the same evaluation budget."""
    lo, hi = np.zeros(9), np.ones(9)
    if method == "bso":
        return BsoOs(cfg.bso_config(), lo, hi, rng)
    if method == "pso":
        return Pso(PsoConfig(population=cfg.population, v_max_frac=cfg.step_scale), lo, hi, rng)
    if method == "random":
        return RandomSearch(cfg.population, lo, hi, rng)
    raise ValueError(f"unknown optimizer {method!r}; choose one of {', '.join(OPTIMIZERS)}")


class OnlineTuner:
    """BSO-OS (or a baseline optimizer, `method`) over normalised gains, scored by
    `rollout_cost` on the robot's current state."""

    def __init__(self, cfg: TunerConfig, rng: np.random.Generator, dt_s: float,
                 v_max: float, w_max: float, method: str = "bso",
                 noise_rng: np.random.Generator | None = None) -> None:
        self.cfg = cfg
        # draws of the noisy rollout (noise_weight > 0): a stream of their own, so the
        # optimizer's own draws are those of the paper's evaluation given the same scores
        self.noise_rng = noise_rng
        self.dt_s, self.v_max, self.w_max = dt_s, v_max, w_max
        self.bso = make_optimizer(cfg, method, rng)  # named for the paper's optimizer
        self.started = False
        self.calls = 0
        self.applied: np.ndarray | None = None  # normalised gains in use
        self.mean_f = float("nan")
        # the last update, for studies of the optimizer (launcher/optimizers.py): the state
        # it scored, the optimizer's best cost there, the cost of the gains used after it
        self.last_update: tuple[TrackState, float, float] | None = None

    def _fitness(self, st: TrackState) -> Callable[[np.ndarray], np.ndarray]:
        cfg = self.cfg

        def evaluate(unit: np.ndarray) -> np.ndarray:
            m = unit.shape[0]
            g = cfg.bounds.scale(unit)
            if cfg.disturbance_weight == 0.0:
                return rollout_cost(g, st, self.dt_s, self.v_max, self.w_max,
                                    cfg.horizon_steps, cfg.theta_weight, None,
                                    cfg.velocity_weight)
            both = np.vstack([g, g])
            off = np.zeros((2 * m, 3))
            off[m:] = cfg.disturbance
            cost = rollout_cost(both, st, self.dt_s, self.v_max, self.w_max,
                                cfg.horizon_steps, cfg.theta_weight, off, cfg.velocity_weight)
            f = cost[:m] + cfg.disturbance_weight * cost[m:]
            if noise is not None:
                f = f + cfg.noise_weight * rollout_cost(
                    g, st, self.dt_s, self.v_max, self.w_max, cfg.horizon_steps,
                    cfg.theta_weight, None, cfg.velocity_weight, noise)
            return f

        noise = None
        if cfg.noise_weight > 0.0 and st.noise_sd > 0.0 and self.noise_rng is not None:
            noise = self.noise_rng.standard_normal((cfg.horizon_steps + 2, 3))
            noise[:, :2] *= st.noise_sd
            noise[:, 2] = 0.0  # e_theta: compass and broadcast heading, not sensed
        return evaluate

    def update(self, st: TrackState) -> None:
        """One tuning step (Algorithm 3, lines 7-21): a candidate, scored with the population."""
        self.calls += 1
        if self.started and (self.calls - 1) % self.cfg.update_every:
            return
        base = self._fitness(st)
        applied_f = [math.inf]

        def evaluate(unit: np.ndarray) -> np.ndarray:
            if self.applied is None:
                return base(unit)
            f = base(np.vstack([unit, self.applied[None, :]]))  # one batch with the applied set
            applied_f[0] = float(f[-1])
            return f[:-1]

        if not self.started:
            self.bso.initialize(evaluate)
            self.started = True
        else:
            self.bso.step(evaluate, reevaluate=True, candidates=self.cfg.candidates_per_update)
        self.mean_f = float(np.mean(self.bso.fit))
        used_f = applied_f[0]
        if self.bso.best_f < applied_f[0] * (1.0 - self.cfg.switch_margin):
            self.applied = self.bso.best_x
            used_f = self.bso.best_f
        self.last_update = (st, self.bso.best_f, used_f)

    def restart(self) -> None:
        """The target changed: large steps again (eq. 18 restarted)."""
        self.bso.restart_schedule()

    @property
    def gains(self) -> np.ndarray:
        """The gains in use: BSO's best, adopted once it beats them by `switch_margin`."""
        assert self.applied is not None, "update() first"
        return self.cfg.bounds.scale(self.applied)

    @property
    def best_f(self) -> float:
        return self.bso.best_f
