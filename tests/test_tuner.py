"""The online evaluation: rollout model and the tuner's choices."""

import numpy as np

from agents.tuner import GainBounds, OnlineTuner, TrackState, TunerConfig, rollout_cost

DT, VMAX, WMAX = 0.1, 0.5, 2.0


def state(e=(0.0, 0.0, 0.0), v=0.25, slot_vel=(0.25, 0.0)) -> TrackState:  # type: ignore[no-untyped-def]
    return TrackState(e, e, e, v, 0.0, slot_vel, 0.0)


def test_steady_state_costs_nothing() -> None:
    g = np.tile([1.0, 0.1, 0.0, 2.0, 0.1, 0.0, 2.0, 0.1, 0.0], (3, 1))
    cost = rollout_cost(g, state(), DT, VMAX, WMAX, 20, 0.1, velocity_weight=0.5)
    assert np.all(cost < 1e-20)


def test_rollout_matches_kinematics_by_hand() -> None:
    # zero gains: the robot keeps v = 0.25 m/s; the slot stands 1 m ahead and still.
    g = np.zeros((1, 9))
    st = state(e=(1.0, 0.0, 0.0), v=0.25, slot_vel=(0.0, 0.0))
    cost = rollout_cost(g, st, DT, VMAX, WMAX, 2, 0.0)
    # after step 1: e_x = 1 - 0.025, after step 2: 1 - 0.05
    assert np.isclose(cost[0], ((1 - 0.025) ** 2 + (1 - 0.05) ** 2) / 2)


def test_tracking_gains_beat_zero_gains() -> None:
    g = np.array([[0.0] * 9, [1.5, 0.2, 0.0, 3.0, 0.2, 0.5, 3.0, 0.2, 0.5]])
    cost = rollout_cost(g, state(e=(0.5, 0.3, 0.2)), DT, VMAX, WMAX, 20, 0.1)
    assert cost[1] < cost[0] / 2


def test_tuner_improves_fitness_and_stays_in_bounds() -> None:
    cfg = TunerConfig()
    tu = OnlineTuner(cfg, np.random.default_rng(3), DT, VMAX, WMAX)
    st = state(e=(0.4, 0.2, 0.1))
    tu.update(st)
    first = tu.best_f
    for _ in range(300):
        tu.update(st)
    assert tu.best_f < first
    b = GainBounds()
    assert np.all(tu.gains >= np.array(b.lower)) and np.all(tu.gains <= np.array(b.upper))


def test_tuner_keeps_adapting() -> None:
    """Cyclic schedule: late in a run the step size is large again (no freeze)."""
    tu = OnlineTuner(TunerConfig(), np.random.default_rng(0), DT, VMAX, WMAX)
    st = state(e=(0.4, 0.2, 0.1))
    xis = []
    for _ in range(3000):
        tu.update(st)
        xis.append(tu.bso.last_xi)
    assert max(xis[-700:]) > 0.1
