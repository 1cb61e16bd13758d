"""Baseline online optimizers for the tuner: particle swarm (PSO) and uniform random search.

They exist so the effect of BSO-OS is measured, not assumed (docs/results.md, baselines): the
online tuner (agents.tuner) can drive either one instead of BSO-OS with the same evaluation
budget, since both share BsoOs's interface: `initialize(evaluate)`, `step(evaluate,
reevaluate, candidates)`, `restart_schedule()`, and `pop`, `fit`, `best_x`, `best_f`,
`last_xi`. In both, `pop` holds the kept individuals (PSO: the personal bests) and `fit` their
fitness, so a step scores the same `population + candidates` rows as a BSO-OS step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.bso import Evaluate, KeptSets

# Clerc & Kennedy (2002) constriction: chi = 0.7298, c1 = c2 = chi * 2.05 = 1.4962, the
# standard PSO setting (SPSO); no tuning was done on the tracking problem.
PSO_INERTIA = 0.7298
PSO_C = 1.4962


@dataclass(frozen=True)
class PsoConfig:
    population: int = 20  # the online BSO-OS population (agents.tuner.TunerConfig)
    inertia: float = PSO_INERTIA
    c_personal: float = PSO_C
    c_global: float = PSO_C
    v_max_frac: float = 0.2  # velocity clamp per dimension, as a fraction of its range: the
    # same scale as the online BSO-OS step (TunerConfig.step_scale)

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be >= 2, got {self.population}")
        if not 0.0 < self.v_max_frac <= 1.0:
            raise ValueError(f"v_max_frac must be in (0, 1], got {self.v_max_frac}")


class _Box(KeptSets):
    """Box bounds, the kept population and its fitness: what both baselines share."""

    def __init__(self, population: int, lower: np.ndarray, upper: np.ndarray,
                 rng: np.random.Generator) -> None:
        self._init_box(lower, upper, population, rng)
        self.population = population
        self.asks = 0
        self.last_xi = 0.0  # size of the last move (normalised units), for telemetry

    def _score(self, evaluate: Evaluate, cands: np.ndarray, reevaluate: bool) -> np.ndarray:
        """Fitness of cands; with `reevaluate`, the kept population is re-scored in the
        same batch (online use: all comparisons on the same state)."""
        if not reevaluate:
            return np.asarray(evaluate(cands), dtype=float)
        f = np.asarray(evaluate(np.vstack([self.pop, cands])), dtype=float)
        self.fit = f[: self.population].copy()
        return f[self.population:]


class Pso(_Box):
    """Asynchronous global-best PSO: each step moves the next `candidates` particles
    (round robin), scores their new positions, and keeps a position as the particle's
    personal best when it is strictly better."""

    def __init__(self, cfg: PsoConfig, lower: np.ndarray, upper: np.ndarray,
                 rng: np.random.Generator) -> None:
        super().__init__(cfg.population, lower, upper, rng)
        self.cfg = cfg
        self.v_max = cfg.v_max_frac * (self.upper - self.lower)
        self.pos = self.pop.copy()
        self.vel = self._random_velocities()

    def _random_velocities(self) -> np.ndarray:
        return self.rng.uniform(-self.v_max, self.v_max, (self.population, self.dim))

    def initialize(self, evaluate: Evaluate) -> None:
        self.fit = np.asarray(evaluate(self.pop), dtype=float).copy()

    def restart_schedule(self) -> None:
        """The target changed: fresh random velocities (the particles spread out again),
        the counterpart of BSO-OS restarting its step size."""
        self.vel = self._random_velocities()

    def _move(self, i: int, gbest: np.ndarray) -> np.ndarray:
        c = self.cfg
        r1, r2 = self.rng.random(self.dim), self.rng.random(self.dim)
        v = (c.inertia * self.vel[i] + c.c_personal * r1 * (self.pop[i] - self.pos[i])
             + c.c_global * r2 * (gbest - self.pos[i]))
        v = np.clip(v, -self.v_max, self.v_max)
        x = self.pos[i] + v
        out = (x < self.lower) | (x > self.upper)
        v[out] = 0.0  # absorbing walls: a particle stops at the bound it hits
        self.pos[i] = np.clip(x, self.lower, self.upper)
        self.vel[i] = v
        return self.pos[i].copy()

    def step(self, evaluate: Evaluate, reevaluate: bool = False, candidates: int = 1) -> None:
        gbest = self.best_x  # from the fitness of the last step, as BSO-OS's clusters
        idx = [(self.asks + j) % self.population for j in range(candidates)]
        self.asks += candidates
        cands = np.vstack([self._move(i, gbest) for i in idx])
        self.last_xi = float(np.mean(np.abs(self.vel[idx])))
        f_cands = self._score(evaluate, cands, reevaluate)
        for i, x, fc in zip(idx, cands, f_cands, strict=True):
            if fc < self.fit[i]:
                self.pop[i] = x
                self.fit[i] = float(fc)


class RandomSearch(_Box):
    """Uniform random search: each step draws `candidates` points uniformly in the box;
    each replaces the worst kept individual when strictly better. No search intelligence at
    all: the null model a guided optimizer must beat at the same budget."""

    def initialize(self, evaluate: Evaluate) -> None:
        self.fit = np.asarray(evaluate(self.pop), dtype=float).copy()

    def restart_schedule(self) -> None:
        """Nothing to restart: every draw is already global."""

    def step(self, evaluate: Evaluate, reevaluate: bool = False, candidates: int = 1) -> None:
        cands = self.rng.uniform(self.lower, self.upper, (candidates, self.dim))
        self.asks += candidates
        self.last_xi = 1.0
        f_cands = self._score(evaluate, cands, reevaluate)
        for x, fc in zip(cands, f_cands, strict=True):
            worst = int(np.argmax(self.fit))
            if fc < self.fit[worst]:
                self.pop[worst] = x
                self.fit[worst] = float(fc)
