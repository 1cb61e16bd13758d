"""BSO-OS: Brain Storm Optimization in the objective space (Algorithms 1-3, eqs. 16-18).

One candidate per call to `step`, so the same object serves the offline benchmark (a
"generation" is `population` candidates, as in the reference C# code, REFERENCE.md s.3) and
the online tuner (one candidate per control step, with a cyclic step-size schedule so it
never freezes: REFERENCE.md s.2).

Semantics kept from the reference code: elites are the top round(n * perc_e) by fitness;
a new individual is one picked individual or a random convex mix of two (eq. 17), plus
xi * N(0, 1) per dimension (eq. 16), clamped to bounds; it replaces the individual with the
same (round-robin) index only if strictly better (eq. 18 selection). Disruption redraws one
random dimension of one random individual uniformly in bounds. Deviation, so the best is
never lost: the disruption never picks the current best individual.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Evaluate = Callable[[np.ndarray], np.ndarray]  # (m, d) candidates -> (m,) fitness, lower is better


@dataclass(frozen=True)
class BsoConfig:
    """BSO-OS parameters; defaults from Shi's reference code unless noted (REFERENCE.md s.3)."""

    population: int = 100  # reference benchmark size; the online tuner uses 20 (docs/method.md)
    perc_e: float = 0.1  # fraction of elites
    p_e: float = 0.2  # probability of generating from elites rather than normals
    p_one: float = 0.8  # probability of generating from one individual rather than two
    p_disrupt: float = 0.1  # probability of a disruption per generation
    slope_k: float = 25.0  # logsig slope k of eq. (18)
    horizon_T: float = 1000.0  # T of eq. (18), in generations
    cyclic: bool = False  # True: t runs modulo T (online tuning keeps adapting)
    step_scale: float = 1.0  # xi is multiplied by this (1.0 in the reference; online: see tuner)
    generation_size: int = 0  # candidates per generation for t and disruption; 0 = population

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be >= 2, got {self.population}")
        for name in ("perc_e", "p_e", "p_one", "p_disrupt"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if self.slope_k <= 0 or self.horizon_T <= 0 or self.step_scale < 0:
            raise ValueError("slope_k and horizon_T must be > 0, step_scale >= 0")

    @property
    def n_elite(self) -> int:
        return min(max(1, round(self.population * self.perc_e)), self.population - 1)


def logsig(x: float) -> float:
    """Logistic sigmoid 1 / (1 + exp(-x)), overflow-safe."""
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    z = math.exp(x)
    return z / (1.0 + z)


def step_size(t: float, cfg: BsoConfig, r: float) -> float:
    """Eq. (18): xi(t) = logsig((T/2 - t) / k) * r, times step_scale; t modulo T if cyclic."""
    if cfg.cyclic:
        t = math.fmod(t, cfg.horizon_T)
    return cfg.step_scale * logsig((cfg.horizon_T / 2.0 - t) / cfg.slope_k) * r


class KeptSets:
    """A population of kept solutions `pop` (unit box) with their fitness `fit` (lower is
    better): the best-so-far accessors every online optimizer here shares."""

    pop: np.ndarray
    fit: np.ndarray

    def _init_box(self, lower: np.ndarray, upper: np.ndarray, population: int,
                  rng: np.random.Generator) -> None:
        """Checked box bounds, and `population` uniform samples in it, not yet scored."""
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        if self.lower.shape != self.upper.shape or np.any(self.lower >= self.upper):
            raise ValueError("bounds must have one shape and lower < upper")
        self.rng = rng
        self.dim = self.lower.size
        self.pop = rng.uniform(self.lower, self.upper, (population, self.dim))
        self.fit = np.full(population, np.inf)

    @property
    def best_index(self) -> int:
        return int(np.argmin(self.fit))

    @property
    def best_x(self) -> np.ndarray:
        return self.pop[self.best_index].copy()

    @property
    def best_f(self) -> float:
        return float(self.fit[self.best_index])


class BsoOs(KeptSets):
    """A BSO-OS population over box bounds [lower, upper]."""

    def __init__(
        self, cfg: BsoConfig, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator
    ) -> None:
        self.cfg = cfg
        self._init_box(lower, upper, cfg.population, rng)
        self.asks = 0  # candidates generated so far
        self.t0 = 0  # ask count at the last schedule restart
        self.last_xi = 0.0

    @property
    def gen_size(self) -> int:
        return self.cfg.generation_size or self.cfg.population

    def initialize(self, evaluate: Evaluate) -> None:
        """Algorithm 1, line 1: evaluate the random initial population."""
        self.fit = np.asarray(evaluate(self.pop), dtype=float).copy()

    def restart_schedule(self) -> None:
        """Restart eq. (18) at t = 0 (large steps again), e.g. when the target changes."""
        self.t0 = self.asks

    def _pick(self, members: np.ndarray) -> np.ndarray:
        """Eq. (17): one member, or a random convex mix of two distinct members."""
        rng = self.rng
        if rng.random() < self.cfg.p_one or members.size < 2:
            return self.pop[members[rng.integers(members.size)]].copy()
        a, b = rng.choice(members, size=2, replace=False)
        r = rng.random()
        return r * self.pop[a] + (1.0 - r) * self.pop[b]

    def propose(self, order: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """Algorithm 2 + eq. (16): a new candidate (clamped) and the index it competes with.
        `order`: the population sorted by fitness, if the caller has it already."""
        if order is None:
            order = np.argsort(self.fit, kind="stable")
        elites, normals = order[: self.cfg.n_elite], order[self.cfg.n_elite :]
        members = elites if self.rng.random() < self.cfg.p_e else normals
        base = self._pick(members)
        t = (self.asks - self.t0) / self.gen_size
        self.last_xi = step_size(t, self.cfg, self.rng.random())
        cand = base + self.last_xi * self.rng.standard_normal(self.dim)
        idx = self.asks % self.cfg.population
        self.asks += 1
        return np.clip(cand, self.lower, self.upper), idx

    def _disrupt(self) -> int | None:
        """Redraw one dimension of one random non-best individual; returns its index."""
        if self.rng.random() >= self.cfg.p_disrupt:
            return None
        best = self.best_index
        others = [i for i in range(self.cfg.population) if i != best]
        i = others[int(self.rng.integers(len(others)))]
        d = int(self.rng.integers(self.dim))
        self.pop[i, d] = self.rng.uniform(self.lower[d], self.upper[d])
        return i

    def step(self, evaluate: Evaluate, reevaluate: bool = False, candidates: int = 1) -> None:
        """`candidates` new individuals: disrupt (once per generation), propose, evaluate in
        one batch, select (each against the individual of its own round-robin index).

        reevaluate=True scores the whole population again together with the candidates, so
        every comparison is between fitnesses measured on the same state (online use).
        """
        disrupted = self._disrupt() if self.asks % self.gen_size == 0 else None
        order = np.argsort(self.fit, kind="stable")  # clusters: once for all candidates
        proposals = [self.propose(order) for _ in range(candidates)]
        cands = np.vstack([c for c, _ in proposals])
        if reevaluate:
            f = np.asarray(evaluate(np.vstack([self.pop, cands])), dtype=float)
            self.fit = f[: self.cfg.population].copy()
            f_cands = f[self.cfg.population :]
        elif disrupted is not None:
            f = np.asarray(evaluate(np.vstack([self.pop[disrupted][None, :], cands])))
            self.fit[disrupted] = float(f[0])
            f_cands = f[1:]
        else:
            f_cands = np.asarray(evaluate(cands), dtype=float)
        for (cand, idx), fc in zip(proposals, f_cands, strict=True):
            if fc < self.fit[idx]:
                self.pop[idx] = cand
                self.fit[idx] = float(fc)
