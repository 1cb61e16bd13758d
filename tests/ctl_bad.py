"""Controllers that go wrong on purpose, for tests/test_controllers.py (loaded by file path,
as `--controller tests/ctl_bad.py:Bad`). Robot ids listed in params["fail"] fail at tick
params["at"] in the way named; every other robot drives straight on."""

from __future__ import annotations

import math
from typing import Any, ClassVar

from agents.api import Action, Observation, Setup


class Bad:
    formation: ClassVar[bool] = False

    def reset(self, setup: Setup) -> None:
        self.how = setup.params.get("fail", {}).get(str(setup.robot_id))
        self.at = int(setup.params.get("at", 5))
        if self.how == "reset":
            raise RuntimeError("no config for me")  # BAD-RESET

    def step(self, obs: Observation) -> Any:
        if obs.tick < self.at or self.how is None:
            return Action(0.2, 0.1, {"heading": obs.heading_rad})
        if self.how == "raise":
            return {"x": 1}["y"]  # BAD-RAISE
        if self.how == "shape":
            return (0.1, 0.2, 0.3)
        if self.how == "nan":
            return Action(math.nan, 0.0)
        if self.how == "big":
            return Action(0.1, 0.0, {"blob": "x" * 2000})
        if self.how == "unserialisable":
            return Action(0.1, 0.0, {"s": {1, 2}})
        raise AssertionError(self.how)


class NoFormation:
    """Not a Controller: no `formation` declaration."""

    def reset(self, setup: Setup) -> None:
        pass

    def step(self, obs: Observation) -> Action:
        return Action(0.0, 0.0)


class Chain:
    """Declares a formation: robot 0 leads straight on, robot i follows i - 1 on wing
    (+1 odd, -1 even) with a plain proportional go-to the slot. Enough to see the world's
    formation metrics apply to a user's controller."""

    formation: ClassVar[bool] = True

    def reset(self, setup: Setup) -> None:
        self.id = setup.robot_id

    def step(self, obs: Observation) -> Action:
        if self.id == 0:
            return Action(0.2, 0.0, leader=True)
        tgt = next((d for d in obs.detections if d.id == self.id - 1), None)
        side = 1 if self.id % 2 else -1
        if tgt is None:  # out of sight: wait (still declaring the slot I keep)
            return Action(0.0, 0.0, side=side, target=self.id - 1)
        x = tgt.range_m * math.cos(tgt.bearing_rad) - 1.0
        y = tgt.range_m * math.sin(tgt.bearing_rad)
        return Action(0.4 * max(0.0, x), 1.5 * math.atan2(y, max(x, 0.1)), side=side,
                      target=self.id - 1)
