"""The controller API's cost on the paper's robot: process CPU time of the in-process tick
loop at N = 21, 300 steps, seed 3, stepping the robots (a) through the API adapter
(agents.api.ControllerRobot around agents.robot.PaperController: what every run does) and
(b) as bare `Robot.step(inbox)` objects (the engine before the API). Same trajectories
(checked); min and median of REPEATS runs, each alternating, CPU time so that the other
processes of a shared machine count less. Writes docs/controller_bench.json.

    python scripts/bench_controller.py
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from agents.config import robot_config
from agents.robot import Robot
from launcher.engine import RobotObjects
from model.spec import spec_for
from wire.messages import decode_inbox, decode_outbox, encode, outbox_message
from world.lockstep import LEADER_ID, TickLoop

N, STEPS, SEED, REPEATS = 21, 300, 3, 11


class BareRobots(RobotObjects):
    """The exchange as it was: Robot objects stepped on the decoded inbox."""

    def __init__(self, spec: Any, ids: list[int], rec: Any) -> None:
        super().__init__(spec, ids, rec)
        cfg = robot_config(spec)
        self.bare = {i: Robot(i, cfg, spec.seed, leader=(i == LEADER_ID)) for i in ids}

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Any]:
        return {i: decode_outbox(encode(outbox_message(self.bare[i].step(
            decode_inbox(data, expect_to=i, check_content=False)))), expect_id=i)
            for i, data in inboxes.items()}


def one(kind: type) -> tuple[float, Any]:
    spec = spec_for(N, STEPS, SEED)
    loop = TickLoop(spec, None, "inprocess")
    ex = kind(spec, loop.world.ids, None)
    t = time.process_time()
    for k in range(STEPS):
        loop.step(k, ex)
    return time.process_time() - t, loop.world.poses.copy()


def main() -> int:
    times: dict[str, list[float]] = {"api": [], "bare": []}
    for _ in range(REPEATS):
        ta, pa = one(RobotObjects)
        tb, pb = one(BareRobots)
        assert (pa == pb).all(), "the API changed the trajectories"
        times["api"].append(ta)
        times["bare"].append(tb)
    out = {k: {"min_s": min(v), "median_s": statistics.median(v)} for k, v in times.items()}
    steps = N * STEPS
    out["overhead_us_per_robot_step_min"] = 1e6 * (out["api"]["min_s"]
                                                   - out["bare"]["min_s"]) / steps
    out["setup"] = {"n": N, "steps": STEPS, "seed": SEED, "repeats": REPEATS}
    print(json.dumps(out, indent=1))
    Path("docs/controller_bench.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
