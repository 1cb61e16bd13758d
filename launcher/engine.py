"""The in-process engine: world + N robots in one process, lockstep, deterministic.

It drives the one tick loop (world/lockstep.py) with an exchange that steps Robot objects.
Messages take the same path they take on the network, minus the network: every inbox and
outbox is encoded to msgpack bytes and decoded with the decoders of `wire`, so the robots see
exactly the dicts a robot process would. Outboxes are fully checked; inboxes, which this
process's own world just built from checked broadcasts, skip the per-entry checks (they are
the identity on valid messages, which tests/test_wire.py shows).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.api import ControllerError
from agents.config import resolve_controller, robot_factory
from model.spec import RunSpec
from wire.messages import (
    decode_inbox,
    decode_outbox,
    encode,
    outbox_message,
    outbox_rows,
    user_values,
)
from world.lockstep import Outbox, TickLoop
from world.recording import end_line, tick_frame

RATE_WINDOW = 20  # ticks over which the recorded ticks/s is measured

StepHook = Callable[[int, float], None]


class RobotObjects:
    """The in-process Exchange: one robot (the run's controller behind the API adapter,
    agents/api.py) per id, stepped in the loop's order. A crashed or paused robot is not
    stepped (no inbox, no outbox: its body stands still and says nothing); a restarted one
    is a fresh controller; a bad actor needs a bus, so here it is only logged. A robot whose
    controller fails (agents.api.ControllerError) is as one whose process exited: from then
    on it is not live, its body stays, and `errors` says which and why."""

    def __init__(self, spec: RunSpec, ids: list[int], rec: Any) -> None:
        self.make, self.rec, self.user = robot_factory(spec), rec, spec.control.user
        self.robots = {i: self.make(i, False) for i in ids}
        self.all = set(ids)
        self.failed: set[int] = set()
        self.errors: list[dict[str, Any]] = []  # summary.json controller_errors

    def live(self) -> set[int]:
        return self.all - self.failed if self.failed else self.all

    def on_fault(self, tick: int, ev: dict[str, Any]) -> None:
        if ev["kind"] == "restart":
            for i in ev["ids"]:
                self.robots[i] = self.make(i, True)
                self.failed.discard(i)
        elif ev["kind"] == "badactor":
            ev["detail"]["applied"] = False  # no bus in one process: nothing to send
        if self.rec is not None:
            self.rec.fault(ev)

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Outbox]:
        outs = {}
        user = self.user
        for i, data in inboxes.items():
            try:
                out = self.robots[i].step(decode_inbox(data, expect_to=i, check_content=False,
                                                       user=user))
            except ControllerError as exc:
                self._failed(i, exc)
                continue
            outs[i] = decode_outbox(encode(outbox_message(out)), expect_id=i, user=user)
        return outs

    def _failed(self, i: int, exc: ControllerError) -> None:
        self.failed.add(i)
        self.errors.append({"id": i, "tick": exc.tick, "reason": exc.reason})
        print(f"simulate: robot {i}: controller error at tick {exc.tick}: {exc.reason}",
              file=sys.stderr)
        if self.rec is not None:
            self.rec.event(f"robot {i}: controller error: {exc.reason}", step=exc.tick,
                           level="WARN")

    def extra(self) -> dict[str, Any]:
        """What the summary adds for a user controller's run."""
        return {"controller_errors": sorted(self.errors, key=lambda e: (e["tick"], e["id"]))} \
            if self.user else {}


class RecorderSink:
    """A tick's frame straight into this process's Recorder (world/recording.py)."""

    def __init__(self, rec: Any, user: bool = False) -> None:
        self.rec, self.rate, self.user = rec, TickRate(), user

    def tick(self, loop: TickLoop, k: int, alive: list[int], outs: dict[int, Outbox]) -> None:
        w = loop.world
        self.rec.add(tick_frame(k, w.poses, outbox_rows(outs), w.inbox_ids, loop.log.l_d,
                                (len(outs), 0, 0), self.rate.tick(), w.present))
        if self.user:  # a user controller's numbers, as the recorder gets them on the bus
            self.rec.user_values(k, {int(i): v for i, v in user_values(outs).items()})


def run_inprocess(spec: RunSpec, out_dir: Path | None, on_step: StepHook | None = None,
                  command_line: str | None = None) -> dict[str, Any]:
    """Run spec.steps ticks; write spec.json, the CSVs and summary.json to out_dir (if
    given) and, if spec.record.enabled, the Rerun recording out_dir/run.rrd
    (docs/recording.md); return the summary. On Ctrl-C the recording is closed (footer
    written) and the summary of the ticks run is written before the interrupt goes on."""
    spec = resolve_controller(spec.check())
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        spec.save(out_dir / "spec.json")
    loop = TickLoop(spec, out_dir, "inprocess")
    rec = _recorder(spec, out_dir, command_line) \
        if spec.record.enabled and out_dir is not None else None
    robots = RobotObjects(spec, loop.world.ids, rec)
    sink = RecorderSink(rec, spec.control.user) if rec is not None else None
    t0 = time.perf_counter()
    try:
        for k in range(spec.steps):
            err = loop.step(k, robots, sink)
            if on_step is not None:
                on_step(k + 1, err)
    except KeyboardInterrupt:
        summary = loop.summary(_timing(loop.done, t0), robots.extra())
        if rec is not None:
            rec.close(f"interrupted at step {loop.done} (Ctrl-C)", summary)
        raise
    summary = loop.summary(_timing(loop.done, t0), robots.extra())
    if rec is not None:
        rec.close(end_line(summary), summary)
    return summary


def _timing(done: int, t0: float) -> dict[str, float]:
    wall = time.perf_counter() - t0
    return {"steps_per_s": done / wall if wall > 0 else 0.0, "wall_s": wall}


class TickRate:
    """Ticks per second over the last RATE_WINDOW ticks (wall clock: I/O, not logic)."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def tick(self) -> float:
        self.times.append(time.perf_counter())
        self.times = self.times[-RATE_WINDOW:]
        dt = self.times[-1] - self.times[0]
        return (len(self.times) - 1) / dt if dt > 0 else float("nan")


def _recorder(spec: RunSpec, out_dir: Path, command_line: str | None) -> Any:
    from model.kinematics import DT_S
    from model.routes import named_route
    from world.recording import Recorder, recording_config
    from world.sensing import SENSOR_RANGE_M

    conf = recording_config(spec, "inprocess", command_line)
    rec = Recorder(out_dir / "run.rrd", f"simulate-n{spec.n}-s{spec.seed}", conf, spec.n,
                   DT_S, named_route(spec.route), SENSOR_RANGE_M,
                   spec.record.inboxes)
    rec.event(f"start: {spec.n} robots in one process (simulate), seed {spec.seed}, "
              f"{spec.steps} steps", step=0)
    return rec
