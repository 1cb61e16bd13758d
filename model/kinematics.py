"""Unicycle kinematics, eq. (1) of the paper, with speed limits.

Arrays in, arrays out: poses are (N, 3) float arrays of (x m, y m, theta rad), commands
(N, 2) arrays of (v m/s, w rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DT_S = 0.1  # control period; the paper gives none, 0.1 s is the MRST toolbox's (REFERENCE.md s.1)
V_MAX_MPS = 0.5  # Mobile Robotics Simulation Toolbox swarm example (REFERENCE.md s.2)
W_MAX_RPS = 2.0  # same source
ROBOT_RADIUS_M = 0.15  # same source; used for drawing only


@dataclass(frozen=True)
class Limits:
    """Speed limits of a robot: 0 <= v <= v_max_mps, |w| <= w_max_rps."""

    v_max_mps: float = V_MAX_MPS
    w_max_rps: float = W_MAX_RPS

    def __post_init__(self) -> None:
        if not (self.v_max_mps > 0 and math.isfinite(self.v_max_mps)):
            raise ValueError(f"v_max_mps must be positive and finite, got {self.v_max_mps}")
        if not (self.w_max_rps > 0 and math.isfinite(self.w_max_rps)):
            raise ValueError(f"w_max_rps must be positive and finite, got {self.w_max_rps}")


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    wrapped = (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def wrap_scalar(a: float) -> float:
    """Scalar fast path of `wrap_angle` (the controller calls it every step)."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w < 0.0:
        w += 2.0 * math.pi
    w -= math.pi
    return w if w < math.pi else -math.pi


def saturate(commands: np.ndarray, limits: Limits) -> np.ndarray:
    """Clip (N, 2) commands to 0 <= v <= v_max and |w| <= w_max; NaN becomes 0 (robot stops)."""
    cmd = np.nan_to_num(np.asarray(commands, dtype=float), nan=0.0)
    out = np.empty_like(cmd)
    out[:, 0] = np.clip(cmd[:, 0], 0.0, limits.v_max_mps)
    out[:, 1] = np.clip(cmd[:, 1], -limits.w_max_rps, limits.w_max_rps)
    return out


def step(poses: np.ndarray, commands: np.ndarray, dt_s: float, limits: Limits) -> np.ndarray:
    """One Euler step of eq. (1) for every robot, after saturating the commands.

    x += v cos(theta) dt, y += v sin(theta) dt, theta += w dt (then wrapped).
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (N, 3), got {poses.shape}")
    commands = np.asarray(commands, dtype=float)
    if commands.shape != (poses.shape[0], 2):
        raise ValueError(f"commands must have shape ({poses.shape[0]}, 2), got {commands.shape}")
    u = saturate(commands, limits)
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + u[:, 0] * np.cos(poses[:, 2]) * dt_s
    out[:, 1] = poses[:, 1] + u[:, 0] * np.sin(poses[:, 2]) * dt_s
    out[:, 2] = wrap_angle(poses[:, 2] + u[:, 1] * dt_s)
    return out
