"""Incremental PID tracking law, eqs. (11)-(14).

dv = K_x . dE_x, dw = K_y . dE_y + K_theta . dE_theta with
dE = [e(k) - e(k-1), e(k), e(k) - 2 e(k-1) + e(k-2)] and K = [kp, ki, kd] per channel,
v(k) = v(k-1) + dv, w(k) = w(k-1) + dw, then saturated (constraint of eq. 15).

e_x (forward error) drives v; e_y (lateral) and e_theta drive w: H of eqs. (7)/(12) and the
rotation of eq. (5), not the paper's prose (REFERENCE.md s.2; docs/method.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GAIN_NAMES = ("kxp", "kxi", "kxd", "kyp", "kyi", "kyd", "ktp", "kti", "ktd")


def delta_e(e_k: float, e_k1: float, e_k2: float) -> tuple[float, float, float]:
    """dE_gamma(k) = [e(k) - e(k-1), e(k), e(k) - 2e(k-1) + e(k-2)]."""
    return (e_k - e_k1, e_k, e_k - 2.0 * e_k1 + e_k2)


def increment(gains: np.ndarray, e: tuple[float, float, float], e1: tuple[float, float, float],
              e2: tuple[float, float, float]) -> tuple[float, float]:
    """(dv, dw) of eq. (11) for 9 gains [Kx, Ky, Ktheta] and errors at k, k-1, k-2."""
    g = gains
    dx = delta_e(e[0], e1[0], e2[0])
    dy = delta_e(e[1], e1[1], e2[1])
    dt = delta_e(e[2], e1[2], e2[2])
    dv = g[0] * dx[0] + g[1] * dx[1] + g[2] * dx[2]
    dw = (g[3] * dy[0] + g[4] * dy[1] + g[5] * dy[2]
          + g[6] * dt[0] + g[7] * dt[1] + g[8] * dt[2])
    return (float(dv), float(dw))


@dataclass
class IncrementalPid:
    """The controller state: the last two errors and the last applied command.

    `v_prev`/`w_prev` hold the command actually applied (after saturation and
    anti-collision), which makes the incremental form free of integral wind-up.
    """

    v_max: float
    w_max: float
    e1: tuple[float, float, float] = (0.0, 0.0, 0.0)
    e2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_prev: float = 0.0
    w_prev: float = 0.0
    primed: bool = field(default=False)

    def reset_history(self, e: tuple[float, float, float]) -> None:
        """Forget the error history (new target): avoids a derivative kick of the jump."""
        self.e1 = e
        self.e2 = e
        self.primed = True

    def command(self, gains: np.ndarray, e: tuple[float, float, float]) -> tuple[float, float]:
        """v(k), w(k) for error e(k), saturated; shifts the error history."""
        if not self.primed:
            self.reset_history(e)
        dv, dw = increment(gains, e, self.e1, self.e2)
        v = min(max(self.v_prev + dv, 0.0), self.v_max)
        w = min(max(self.w_prev + dw, -self.w_max), self.w_max)
        self.e2 = self.e1
        self.e1 = e
        return (v, w)

    def applied(self, v: float, w: float) -> None:
        """Record the command actually sent (after anti-collision)."""
        self.v_prev = v
        self.w_prev = w
