"""Incremental PID, eqs. (11)-(14): one step by hand, saturation, history."""

import numpy as np

from agents.pid import IncrementalPid, delta_e, increment


def test_delta_e_by_hand() -> None:
    assert delta_e(3.0, 2.0, 0.5) == (1.0, 3.0, 3.0 - 4.0 + 0.5)


def test_one_increment_by_hand() -> None:
    g = np.array([1.0, 0.5, 0.25, 2.0, 0.1, 0.0, 3.0, 0.0, 1.0])
    e, e1, e2 = (0.3, 0.2, 0.1), (0.1, 0.1, 0.0), (0.0, 0.0, 0.0)
    dv, dw = increment(g, e, e1, e2)
    # dv = 1 (0.3-0.1) + 0.5 (0.3) + 0.25 (0.3 - 0.2 + 0) = 0.2 + 0.15 + 0.025
    assert np.isclose(dv, 0.375)
    # dw = 2 (0.2-0.1) + 0.1 (0.2) + 0 + 3 (0.1-0) + 0 + 1 (0.1 - 0 + 0) = 0.2+0.02+0.3+0.1
    assert np.isclose(dw, 0.62)


def test_command_accumulates_and_saturates() -> None:
    pid = IncrementalPid(v_max=0.5, w_max=2.0)
    g = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # pure integral
    v, w = pid.command(g, (0.2, -0.3, 0.0))
    assert np.isclose(v, 0.2) and np.isclose(w, -0.3)
    pid.applied(v, w)
    v, w = pid.command(g, (0.2, -0.3, 0.0))
    assert np.isclose(v, 0.4) and np.isclose(w, -0.6)
    pid.applied(v, w)
    v, _ = pid.command(g, (0.2, -0.3, 0.0))
    assert v == 0.5  # v_max
    pid.applied(v, w)
    v, _ = pid.command(g, (-5.0, 0.0, 0.0))
    assert v == 0.0  # no reverse
