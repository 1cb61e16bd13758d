"""Heading consensus (a noise-free Vicsek model) as a controller of the API: every robot
drives at one speed and turns towards the circular mean of its own heading and the headings
its neighbours broadcast; connected robots agree on one heading.

    launcher simulate --controller examples.consensus:HeadingConsensus --n 21 --steps 300

Params (--controller-params JSON): "speed_mps" (default 0.2), "gain" (rad/s per rad of
disagreement, default 1.0).
"""

from __future__ import annotations

import math
from typing import ClassVar

from agents.api import Action, Observation, Setup


class HeadingConsensus:
    formation: ClassVar[bool] = False  # scored by the flocking metrics (order parameter)

    def reset(self, setup: Setup) -> None:
        self.speed = float(setup.params.get("speed_mps", 0.2))
        self.gain = float(setup.params.get("gain", 1.0))
        self.w_max = setup.w_max_rps

    def step(self, obs: Observation) -> Action:
        sx, sy = 1.0, 0.0  # my own heading, in my frame
        for bc in obs.heard.values():
            h = bc.get("heading")
            if isinstance(h, float):
                sx, sy = sx + math.cos(h - obs.heading_rad), sy + math.sin(h - obs.heading_rad)
        err = math.atan2(sy, sx)  # the mean heading relative to mine
        w = max(-self.w_max, min(self.w_max, self.gain * err))
        return Action(self.speed, w, broadcast={"heading": obs.heading_rad},
                      telemetry={"disagreement_rad": err, "heard": len(obs.heard)})
