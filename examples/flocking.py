"""Reynolds flocking (Reynolds 1987) as a controller of the API: separation, alignment and
cohesion from what the robot senses and hears, no leader, no world coordinates.

    launcher simulate --controller examples.flocking:Reynolds --n 21 --steps 300

Each robot broadcasts its compass heading. Every tick it adds three vectors in its own
frame: away from neighbours closer than `separation_m` (weighted by how close), towards the
mean of the headings it heard (alignment, a unit vector) and towards the centroid of the
robots it senses (cohesion, at most a unit vector); it turns towards the sum and drives at
cruise speed, slower when the sum points away. Params (--controller-params JSON): any of
the class attributes below.
"""

from __future__ import annotations

import math
from typing import ClassVar

from agents.api import Action, Observation, Setup


class Reynolds:
    formation: ClassVar[bool] = False  # scored by the flocking metrics

    separation_m = 1.0  # closer than this: steer away
    w_separation = 1.5
    w_alignment = 1.0
    w_cohesion = 0.5
    turn_gain = 1.5  # rad/s per rad of heading error
    cruise_mps = 0.3

    def reset(self, setup: Setup) -> None:
        for key, value in setup.params.items():
            if not hasattr(self, key):
                raise ValueError(f"unknown parameter {key!r}")
            setattr(self, key, float(value))
        self.w_max = setup.w_max_rps

    def step(self, obs: Observation) -> Action:
        sx = sy = ax = ay = cx = cy = 0.0
        for d in obs.detections:
            x, y = d.range_m * math.cos(d.bearing_rad), d.range_m * math.sin(d.bearing_rad)
            cx, cy = cx + x, cy + y
            if 0.0 < d.range_m < self.separation_m:
                push = (self.separation_m - d.range_m) / (self.separation_m * d.range_m)
                sx, sy = sx - push * x, sy - push * y
            bc = obs.heard.get(d.id)
            if bc is not None and isinstance(bc.get("heading"), float):
                rel = bc["heading"] - obs.heading_rad  # their heading in my frame
                ax, ay = ax + math.cos(rel), ay + math.sin(rel)
        n = len(obs.detections)
        c = max(1.0, math.hypot(cx, cy) / max(n, 1))  # cohesion: towards the centroid,
        cx, cy = cx / (max(n, 1) * c), cy / (max(n, 1) * c)  # at most a unit vector
        norm = math.hypot(ax, ay)
        if norm > 0:
            ax, ay = ax / norm, ay / norm
        gx = 1.0 + self.w_separation * sx + self.w_alignment * ax + self.w_cohesion * cx
        gy = self.w_separation * sy + self.w_alignment * ay + self.w_cohesion * cy
        err = math.atan2(gy, gx)  # where to go, own frame (1.0: keep going straight)
        w = max(-self.w_max, min(self.w_max, self.turn_gain * err))
        v = self.cruise_mps * max(0.0, math.cos(err))
        return Action(v, w, broadcast={"heading": obs.heading_rad},
                      telemetry={"neighbours": n, "steer_rad": err})
