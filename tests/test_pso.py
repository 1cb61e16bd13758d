"""Baseline optimizers (PSO, random search): they optimise, keep bounds and their best, and
plug into the online tuner with BSO-OS's evaluation budget."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agents.pso import Pso, PsoConfig, RandomSearch
from agents.tuner import OnlineTuner, TrackState, TunerConfig

LO, HI = -5.12 * np.ones(9), 5.12 * np.ones(9)


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum(x**2, axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    return 10 * x.shape[1] + np.sum(x**2 - 10 * np.cos(2 * np.pi * x), axis=1)


def run(opt: Pso | RandomSearch, f, evals: int, batch: int = 4) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    opt.initialize(f)
    f0 = opt.best_f
    for _ in range(evals // batch):
        opt.step(f, candidates=batch)
    return f0, opt.best_f


def test_pso_converges_on_sphere() -> None:
    f0, f1 = run(Pso(PsoConfig(population=30, v_max_frac=0.5), LO, HI,
                     np.random.default_rng(1)), sphere, 20_000)
    assert f0 > 5.0 and f1 < 1e-4


def test_pso_improves_on_rastrigin() -> None:
    f0, f1 = run(Pso(PsoConfig(population=30, v_max_frac=0.5), LO, HI,
                     np.random.default_rng(1)), rastrigin, 20_000)
    assert f1 < f0 / 3


def test_random_search_improves_but_less_than_pso() -> None:
    fr0, fr1 = run(RandomSearch(30, LO, HI, np.random.default_rng(1)), sphere, 20_000)
    _, fp1 = run(Pso(PsoConfig(population=30, v_max_frac=0.5), LO, HI,
                     np.random.default_rng(1)), sphere, 20_000)
    assert fr1 < fr0 and fp1 < fr1 / 100  # blind sampling in 9-D stalls far from 0


@given(st.integers(0, 10_000), st.integers(1, 40), st.sampled_from(["pso", "random"]))
def test_best_never_lost_and_within_bounds(seed: int, steps: int, kind: str) -> None:
    lo, hi = -np.ones(9), 2 * np.ones(9)
    rng = np.random.default_rng(seed)
    opt = Pso(PsoConfig(population=10), lo, hi, rng) if kind == "pso" else \
        RandomSearch(10, lo, hi, rng)
    opt.initialize(rastrigin)
    best = opt.best_f
    for _ in range(steps):
        opt.step(rastrigin, candidates=3)
        assert opt.best_f <= best
        best = opt.best_f
        assert np.all(opt.pop >= lo) and np.all(opt.pop <= hi)
        if isinstance(opt, Pso):
            assert np.all(opt.pos >= lo) and np.all(opt.pos <= hi)
            assert np.all(np.abs(opt.vel) <= opt.v_max + 1e-12)


def test_same_evaluation_budget_as_bso() -> None:
    """Each tuner update scores population + candidates rows (x2 with the disturbance)."""
    sizes: dict[str, list[int]] = {}
    for method in ("bso", "pso", "random"):
        tu = OnlineTuner(TunerConfig(), np.random.default_rng(0), 0.1, 0.5, 2.0, method)
        seen: list[int] = []
        real = tu.bso.step

        def spy(evaluate, reevaluate=False, candidates=1, real=real, seen=seen):  # type: ignore[no-untyped-def]
            def counted(x: np.ndarray) -> np.ndarray:
                seen.append(x.shape[0])
                return evaluate(x)
            return real(counted, reevaluate=reevaluate, candidates=candidates)

        tu.bso.step = spy  # type: ignore[method-assign]
        st_ = TrackState((0.4, 0.2, 0.1), (0.4, 0.2, 0.1), (0.4, 0.2, 0.1), 0.25, 0.0,
                         (0.25, 0.0), 0.0)
        for _ in range(60):
            tu.update(st_)
        sizes[method] = seen
        assert np.all(tu.gains >= 0)
    assert sizes["bso"] == sizes["pso"] == sizes["random"] and len(sizes["bso"]) == 9
    assert sizes["bso"][0] == 20 + 6
