"""BSO-OS: benchmark improvement on 9-D functions and invariants (best kept, bounds held)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agents.bso import BsoConfig, BsoOs, logsig, step_size


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum(x**2, axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    return 10 * x.shape[1] + np.sum(x**2 - 10 * np.cos(2 * np.pi * x), axis=1)


def run(f, gens: int, seed: int = 1) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    cfg = BsoConfig(population=100, horizon_T=gens)
    opt = BsoOs(cfg, -5.12 * np.ones(9), 5.12 * np.ones(9), np.random.default_rng(seed))
    opt.initialize(f)
    f0 = opt.best_f
    for _ in range(gens * cfg.population):
        opt.step(f)
    return f0, opt.best_f


def test_sphere_converges() -> None:
    f0, f1 = run(sphere, 200)
    assert f0 > 5.0 and f1 < 1e-4


def test_rastrigin_improves() -> None:
    f0, f1 = run(rastrigin, 200)
    assert f1 < f0 / 5  # multimodal: a large improvement, not the global optimum


def test_step_size_schedule() -> None:
    cfg = BsoConfig(horizon_T=1000, slope_k=25)
    assert step_size(0, cfg, 1.0) > 0.99  # ~1 until T/2 ...
    assert step_size(1000, cfg, 1.0) < 1e-8  # ... ~0 after: the paper's schedule freezes
    cyc = BsoConfig(horizon_T=200, slope_k=20, cyclic=True)
    assert step_size(200, cyc, 1.0) == step_size(0, cyc, 1.0)  # cyclic: adapts again
    assert logsig(0.0) == 0.5 and logsig(-1000) == 0.0


@given(st.integers(0, 10_000), st.integers(1, 60))
def test_best_never_lost_and_within_bounds(seed: int, steps: int) -> None:
    lo, hi = -np.ones(9), 2 * np.ones(9)
    cfg = BsoConfig(population=10, p_disrupt=0.5, horizon_T=steps)
    opt = BsoOs(cfg, lo, hi, np.random.default_rng(seed))
    opt.initialize(rastrigin)
    best = opt.best_f
    for _ in range(steps):
        cand, _ = opt.propose()
        assert np.all(cand >= lo) and np.all(cand <= hi)
        opt.step(rastrigin)
        assert opt.best_f <= best
        best = opt.best_f
        assert np.all(opt.pop >= lo) and np.all(opt.pop <= hi)


def test_same_seed_same_run() -> None:
    assert run(sphere, 20, seed=7) == run(sphere, 20, seed=7)
