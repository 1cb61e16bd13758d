"""The in-process engine: world + N robots in one process, lockstep, deterministic.

Messages take the same path they take on the network, minus the network: every inbox and
outbox is encoded to msgpack bytes and decoded with the decoders of `wire`, so the robots see
exactly the dicts a robot process would. Outboxes are fully checked; inboxes, which this
process's own world just built from checked broadcasts, skip the per-entry checks (they are
the identity on valid messages, which tests/test_wire.py shows).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from agents.robot import Robot, RobotConfig
from wire.messages import decode_inbox, decode_outbox, encode, outbox_message, outbox_rows
from world import faultmetrics
from world.faults import FaultPlan, FaultRunner
from world.recording import INBOXES_DEFAULT, end_line, tick_frame
from world.runlog import RunLog, write_summary
from world.world import World, WorldConfig

LEADER_ID = 0
RATE_WINDOW = 20  # ticks over which the recorded ticks/s is measured


@dataclass(frozen=True)
class RunConfig:
    n_robots: int
    steps: int
    seed: int
    route: str = "straight"
    world: WorldConfig | None = None
    robot: RobotConfig = field(default_factory=RobotConfig)

    def __post_init__(self) -> None:
        """`route` names the robots' route: a default robot config takes it; an explicit one
        must have it (RunConfig(n, s, k, "uturn") once ran the straight route silently)."""
        from agents.route import named_route

        want = named_route(self.route)
        if self.robot.route != want:
            if self.robot == RobotConfig():
                object.__setattr__(self, "robot", replace(self.robot, route=want))
            else:
                raise ValueError(f"RunConfig route {self.route!r} differs from the robot "
                                 "config's route")

    def world_config(self) -> WorldConfig:
        return self.world or WorldConfig(n_robots=self.n_robots, dt_s=self.robot.dt_s)

    def describe(self) -> dict[str, Any]:
        r = self.robot
        return {"n_robots": self.n_robots, "steps": self.steps, "seed": self.seed,
                "dt_s": r.dt_s, "route": self.route, "behaviour": r.behaviour,
                "tuning": r.tuning, "error_filter": r.error_filter}


StepHook = Callable[[int, float], None]


def run_inprocess(cfg: RunConfig, out_dir: Path | None,
                  on_step: StepHook | None = None, record: bool = False,
                  command_line: str | None = None,
                  record_inboxes: tuple[int, ...] | None = INBOXES_DEFAULT,
                  plan: FaultPlan | None = None) -> dict[str, Any]:
    """Run cfg.steps ticks; write CSVs + summary.json to out_dir (if given) and, with
    `record`, a Rerun recording out_dir/run.rrd (docs/recording.md) with the inbox lines of
    `record_inboxes` (None: every robot); return the summary.
    On Ctrl-C the recording is closed (footer written) before the interrupt goes on.

    Faults (docs/faults.md), the in-process way: a crashed or paused robot is not stepped
    (no inbox, no outbox: its body stands still and says nothing); a restarted one is a
    fresh follower `Robot`; a bad actor needs a bus, so here it is only logged."""
    plan = plan or FaultPlan()
    world = World(cfg.world_config(), cfg.seed, plan.late_ids())
    runner = FaultRunner(plan, world, cfg.seed, LEADER_ID)
    trace = faultmetrics.LeaderTrace(world.cfg.sensor.range_m)
    rec = _recorder(cfg, out_dir, command_line, record_inboxes, plan) \
        if record and out_dir is not None else None
    robots = {i: Robot(i, cfg.robot, cfg.seed, leader=(i == LEADER_ID)) for i in world.ids}
    log = RunLog(out_dir, cfg.n_robots, LEADER_ID, cfg.robot.l_d_m)
    rate = TickRate()
    t0 = time.perf_counter()
    k = 0
    try:
        for k in range(cfg.steps):
            for ev in runner.begin_tick(k):
                if ev["kind"] == "restart":
                    for i in ev["ids"]:
                        robots[i] = Robot(i, cfg.robot, cfg.seed, leader=False)
                elif ev["kind"] == "badactor":
                    ev["detail"]["applied"] = False  # no bus in one process: nothing to send
                if rec is not None:
                    rec.fault(ev)
            outs = {}
            for i, data in world.inbox_bytes(runner.stepped if plan else None).items():
                inbox = decode_inbox(data, expect_to=i, check_content=False)
                out = robots[i].step(inbox)
                outs[i] = decode_outbox(encode(outbox_message(out)), expect_id=i)
            err = log.record(k, world.poses, outs, world.present)
            if plan:
                trace.record(world.poses, outs, runner.groups_at(k), log.last_sep)
            if rec is not None:
                rec.add(tick_frame(k, world.poses, outbox_rows(outs), world.inbox_ids,
                                   cfg.robot.l_d_m, (len(outs), 0, 0), rate.tick(),
                                   world.present))
            world.apply(outs)
            if on_step is not None:
                on_step(k + 1, err)
    except KeyboardInterrupt:
        if rec is not None:
            rec.close(f"interrupted at step {k} (Ctrl-C)")
        raise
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
        rec.close(end_line(summary), summary)
    return summary


class TickRate:
    """Ticks per second over the last RATE_WINDOW ticks (wall clock: I/O, not logic)."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def tick(self) -> float:
        self.times.append(time.perf_counter())
        self.times = self.times[-RATE_WINDOW:]
        dt = self.times[-1] - self.times[0]
        return (len(self.times) - 1) / dt if dt > 0 else float("nan")



def _recorder(cfg: RunConfig, out_dir: Path, command_line: str | None,
              inboxes: tuple[int, ...] | None, plan: FaultPlan) -> Any:
    from world.recording import Recorder, package_versions

    out_dir.mkdir(parents=True, exist_ok=True)
    wc = cfg.world_config()
    conf = {"mode": "inprocess", **cfg.describe(), "l_d_m": cfg.robot.l_d_m,
            "sensor_range_m": wc.sensor.range_m, "command_line": command_line or "(library)",
            "recorded_inboxes": "all" if inboxes is None else list(inboxes),
            "versions": package_versions()}
    if plan:
        conf["faults"] = json.loads(plan.to_json())
    rec = Recorder(out_dir / "run.rrd", f"simulate-n{cfg.n_robots}-s{cfg.seed}", conf,
                   cfg.n_robots, cfg.robot.dt_s, cfg.robot.route, wc.sensor.range_m, inboxes)
    rec.event(f"start: {cfg.n_robots} robots in one process (simulate), seed {cfg.seed}, "
              f"{cfg.steps} steps", step=0)
    return rec
