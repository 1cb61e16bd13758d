"""The in-process engine: world + N robots in one process, lockstep, deterministic.

Messages take the same path they take on the network, minus the network: every inbox and
outbox is encoded to msgpack bytes and decoded with the decoders of `wire`, so the robots see
exactly the dicts a robot process would. Outboxes are fully checked; inboxes, which this
process's own world just built from checked broadcasts, skip the per-entry checks (they are
the identity on valid messages, which tests/test_wire.py shows).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.robot import Robot, RobotConfig
from wire.messages import decode_inbox, decode_outbox, encode, outbox_message
from world import faultmetrics
from world.faults import FaultPlan, FaultRunner, describe_event
from world.runlog import RunLog, write_summary
from world.world import World, WorldConfig

LEADER_ID = 0


@dataclass(frozen=True)
class RunConfig:
    n_robots: int
    steps: int
    seed: int
    route: str = "straight"
    world: WorldConfig | None = None
    robot: RobotConfig = field(default_factory=RobotConfig)

    def world_config(self) -> WorldConfig:
        return self.world or WorldConfig(n_robots=self.n_robots, dt_s=self.robot.dt_s)

    def describe(self) -> dict[str, Any]:
        r = self.robot
        return {"n_robots": self.n_robots, "steps": self.steps, "seed": self.seed,
                "dt_s": r.dt_s, "route": self.route, "behaviour": r.behaviour,
                "tuning": r.tuning}


StepHook = Callable[[int, float], None]


def run_inprocess(cfg: RunConfig, out_dir: Path | None,
                  on_step: StepHook | None = None, record: bool = False,
                  plan: FaultPlan | None = None) -> dict[str, Any]:
    """Run cfg.steps ticks; write CSVs + summary.json to out_dir (if given) and, with
    `record`, a Rerun recording out_dir/run.rrd; return the summary.

    Faults (docs/faults.md), the in-process way: a crashed or paused robot is not stepped
    (no inbox, no outbox: its body stands still and says nothing); a restarted one is a
    fresh follower `Robot`; a bad actor needs a bus, so here it is only logged."""
    plan = plan or FaultPlan()
    world = World(cfg.world_config(), cfg.seed)
    runner = FaultRunner(plan, world, cfg.seed, LEADER_ID)
    trace = faultmetrics.LeaderTrace(world.cfg.sensor.range_m)
    rec = None
    if record and out_dir is not None:
        from world.recording import Recorder

        out_dir.mkdir(parents=True, exist_ok=True)
        rec = Recorder(out_dir / "run.rrd", f"simulate-n{cfg.n_robots}-s{cfg.seed}",
                       {"mode": "inprocess", **cfg.describe()})
        rec.event(0, f"start: {cfg.n_robots} robots in one process, seed {cfg.seed}")
    robots = {i: Robot(i, cfg.robot, cfg.seed, leader=(i == LEADER_ID)) for i in world.ids}
    log = RunLog(out_dir, cfg.n_robots, LEADER_ID, cfg.robot.l_d_m)
    t0 = time.perf_counter()
    for k in range(cfg.steps):
        for ev in runner.begin_tick(k):
            if ev["kind"] == "restart":
                for i in ev["ids"]:
                    robots[i] = Robot(i, cfg.robot, cfg.seed, leader=False)
            elif ev["kind"] == "badactor":
                ev["detail"]["applied"] = False  # no bus in one process: nothing to send on
            if rec is not None:
                rec.event(k, describe_event(ev))
        outs = {}
        for i, data in world.inbox_bytes(runner.stepped if plan else None).items():
            inbox = decode_inbox(data, expect_to=i, check_content=False)
            out = robots[i].step(inbox)
            outs[i] = decode_outbox(encode(outbox_message(out)), expect_id=i)
        err = log.record(k, world.poses, outs, world.present)
        if plan:
            trace.record(world.poses, outs, runner.groups_at(k), log.last_sep)
        if rec is not None:
            rec.tick(k, world.poses, outs, err, log.last_sep)
        world.apply(outs)
        if on_step is not None:
            on_step(k + 1, err)
    wall = time.perf_counter() - t0
    log.close_series(world.poses, world.present)
    timing = {"steps_per_s": cfg.steps / wall if wall > 0 else 0.0, "wall_s": wall}
    summary = log.summary({"mode": "inprocess", **cfg.describe()}, world.poses, timing,
                          set(runner.stepped) if plan else None)
    if plan:
        summary.update(faultmetrics.report(runner, trace, log, world.poses, world.present,
                                           world.cfg.dt_s))
        if out_dir is not None:
            faultmetrics.write_leaders_csv(out_dir / "leaders.csv", trace)
    if out_dir is not None:
        write_summary(out_dir, summary)
    if rec is not None:
        rec.close(cfg.steps, f"end: mean error {summary['mean_error_m']} m, convergence step "
                  f"{summary['convergence_step']}, valid V {summary['valid_v']}")
    return summary
