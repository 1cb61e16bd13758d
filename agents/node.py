"""The robot process: one `Robot` behind its own Zenoh session.

It subscribes to its own inbox key only, answers each tick's inbox with one outbox, holds a
liveliness token while it runs, and ends on SIGTERM/SIGINT, on the world's "done" status, or
after `--idle-timeout` seconds without an inbox or a world status (a robot the world does not
serve, one not yet arrived for instance, still hears its progress). A malformed inbox is
counted and dropped.

    python -m agents.node --spec DIR/spec.json --id 3 --run RUN --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import os
import queue
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from agents.api import ControllerError, ControllerLoadError
from agents.config import robot_factory
from model.spec import RunSpec
from wire import keys
from wire.messages import WireError, decode_inbox, encode, outbox_message
from wire.proc import die_with_parent, stop_event
from wire.status import EXIT_CONTROLLER_ERROR, EXIT_IDLE, decode_status, encode_status
from wire.zsession import add_bus_arguments, add_spec_argument, check_bus_arguments, load_spec


@dataclass(frozen=True)
class NodeConfig:
    robot_id: int
    spec: RunSpec
    run: str
    connect: str | None
    zenoh_config: Path | None
    fresh: bool  # a restarted robot: a follower with fresh state, whatever its id
    idle_timeout_s: float
    parent_pid: int | None

    @property
    def leader(self) -> bool:
        return self.robot_id == 0 and not self.fresh


def parse(argv: list[str] | None) -> NodeConfig:
    p = argparse.ArgumentParser(prog="agents.node")
    p.add_argument("--id", type=int, required=True)
    add_bus_arguments(p)
    add_spec_argument(p)
    p.add_argument("--restarted", action="store_true",
                   help="a fresh follower (fault restart), even robot 0")
    p.add_argument("--idle-timeout", type=float, default=60.0)
    a = p.parse_args(argv)
    check_bus_arguments(p, a)
    spec = load_spec(p, a.spec)
    if not 0 <= a.id < spec.n:
        p.error(f"--id {a.id} is not a robot of this run (0..{spec.n - 1})")
    return NodeConfig(a.id, spec, keys.check_run_id(a.run), a.connect, a.zenoh_config,
                      a.restarted, a.idle_timeout, a.parent_pid)


ROBOT_NICE = 5  # a robot runs this much nicer than its launcher (docs/performance.md)
NICE_ENV = "BSO_ROBOT_NICE"  # benchmarks: another increment (0: the world's priority)
SCHED_ENV = "BSO_ROBOT_SCHED"  # benchmarks: "normal" keeps SCHED_OTHER (default SCHED_BATCH)


def lower_priority() -> None:
    """Yield the CPU to the world: in real time the world's part of a tick (integration,
    sensing, the inboxes' puts) is on every robot's critical path, and the robots woken by
    the first inboxes took the cores from the world while it still put the others' (its
    main thread waited on the run queue ~10 times as long as it ran). SCHED_BATCH: a robot
    woken does not preempt the running world; nice ROBOT_NICE: a smaller share against it.
    Called before Zenoh starts its threads, which inherit both (per thread on Linux).
    Never raises a priority; changes no result (lockstep waits for every robot)."""
    try:
        by = max(0, int(os.environ.get(NICE_ENV, ROBOT_NICE)))
    except ValueError:
        by = ROBOT_NICE
    try:
        if by:
            os.nice(by)
        if os.environ.get(SCHED_ENV, "batch") == "batch" and hasattr(os, "SCHED_BATCH"):
            os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:
        pass


def run(cfg: NodeConfig) -> int:
    import zenoh

    from wire.zsession import client_config, lean_runtime, open_session

    lean_runtime()
    lower_priority()
    die_with_parent(cfg.parent_pid)
    stop = stop_event()
    try:  # the run's controller, imported here (a zygote's fork too: after the fork)
        make = robot_factory(cfg.spec)
    except ControllerLoadError as exc:
        print(f"robot {cfg.robot_id}: {exc}", file=sys.stderr)
        return EXIT_CONTROLLER_ERROR
    robot = make(cfg.robot_id, cfg.fresh)
    user = cfg.spec.control.user
    noop = cfg.spec.processes.noop
    inbox_q: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
    heard = [time.monotonic()]  # when the world's status was last heard
    session = open_session(client_config(cfg.connect, cfg.zenoh_config))
    pub = session.declare_publisher(keys.robot_out(cfg.run, cfg.robot_id),
                                    congestion_control=zenoh.CongestionControl.BLOCK,
                                    express=False)  # batching is faster (docs/performance.md)
    # the callback runs on Zenoh's receive thread itself (indirect=False: no Python thread
    # between), and only queues the bytes: it never blocks, so it cannot starve that thread
    sub = session.declare_subscriber(keys.robot_in(cfg.run, cfg.robot_id), zenoh.handlers.Callback(
        lambda s: inbox_q.put(s.payload.to_bytes()), indirect=False))

    def on_status(sample: zenoh.Sample) -> None:
        try:
            event = decode_status(sample.payload.to_bytes())["event"]
        except WireError:
            return  # not a status of the world's: not a sign of it either
        heard[0] = time.monotonic()  # the world is there, even if it serves us nothing
        if event in ("done", "failed"):
            stop.set()
            inbox_q.put(None)

    status = session.declare_subscriber(keys.world_status(cfg.run), on_status)
    token = session.liveliness().declare_token(keys.alive_robot(cfg.run, cfg.robot_id))
    invalid = stale = 0
    canned: dict | None = None  # type: ignore[type-arg]
    last_tick = -1
    last_rx = time.monotonic()
    try:
        while not stop.is_set():
            try:
                data = inbox_q.get(timeout=0.2)
            except queue.Empty:
                if time.monotonic() - max(last_rx, heard[0]) > cfg.idle_timeout_s:
                    print(f"robot {cfg.robot_id}: no inbox for {cfg.idle_timeout_s} s, "
                          "leaving", file=sys.stderr)
                    return EXIT_IDLE
                continue
            if data is None:
                break
            last_rx = time.monotonic()
            try:
                inbox = decode_inbox(data, expect_to=cfg.robot_id, user=user)
            except WireError as exc:
                invalid += 1
                if invalid <= 5:
                    print(f"robot {cfg.robot_id}: dropped an inbox: {exc}", file=sys.stderr)
                continue
            if inbox["tick"] <= last_tick:
                stale += 1
                continue
            last_tick = inbox["tick"]
            if noop:  # same message size, no robot work
                canned = canned or outbox_message(robot.step(inbox))
                canned["tick"], canned["seq"] = inbox["tick"], canned["seq"] + 1
                pub.put(encode(canned))
                continue
            try:
                out = robot.step(inbox)
            except ControllerError as exc:
                _report(session, cfg, exc)
                return EXIT_CONTROLLER_ERROR
            pub.put(encode(outbox_message(out)))
    finally:
        for obj in (token, status, sub, pub):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        session.close()
    if invalid or stale:
        print(f"robot {cfg.robot_id}: {invalid} invalid and {stale} stale inboxes dropped",
              file=sys.stderr)
    return 0


def _report(session: object, cfg: NodeConfig, exc: ControllerError) -> None:
    """The controller failed: say so once, on stderr and on robot/i/status (the world puts
    it in the summary), before the process exits with EXIT_CONTROLLER_ERROR."""
    print(f"robot {cfg.robot_id}: controller error at tick {exc.tick}: {exc.reason}",
          file=sys.stderr)
    data = encode_status("controller_error", id=cfg.robot_id, tick=exc.tick,
                         reason=exc.reason)
    import zenoh

    session.put(keys.robot_status(cfg.run, cfg.robot_id), data,  # type: ignore[attr-defined]
                congestion_control=zenoh.CongestionControl.BLOCK)


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
