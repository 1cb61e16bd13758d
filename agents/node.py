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
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import robot_config
from agents.robot import Robot
from model.spec import RunSpec
from wire import keys
from wire.messages import WireError, decode_inbox, encode, outbox_message
from wire.proc import die_with_parent, stop_event
from wire.status import decode_status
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


class InboxHandler:
    """Answers each inbox where it arrives, on the subscriber's callback thread: decode, step,
    publish. No hand-off to another thread (a queue and a wake-up of the main thread cost
    ~0.1 ms per tick, docs/performance.md). The lock keeps one inbox at a time in the Robot
    even if zenoh ever ran two callbacks at once. The put blocks at most for the one
    outbox of the tick (lockstep sends one inbox per tick, and the next only after it)."""

    def __init__(self, cfg: NodeConfig, robot: Robot, put: Callable[[bytes], None]) -> None:
        self.cfg, self.robot, self.put = cfg, robot, put
        self.lock = threading.Lock()
        self.invalid = self.stale = 0
        self.last_tick = -1
        self.last_rx = time.monotonic()
        self.canned: dict[str, Any] | None = None

    def __call__(self, data: bytes) -> None:
        with self.lock:
            self.last_rx = time.monotonic()
            try:
                inbox = decode_inbox(data, expect_to=self.cfg.robot_id)
            except WireError as exc:
                self.invalid += 1
                if self.invalid <= 5:
                    print(f"robot {self.cfg.robot_id}: dropped an inbox: {exc}", file=sys.stderr)
                return
            if inbox["tick"] <= self.last_tick:
                self.stale += 1
                return
            self.last_tick = inbox["tick"]
            if self.cfg.spec.processes.noop:  # same message size, no robot work
                canned = self.canned = self.canned or outbox_message(self.robot.step(inbox))
                canned["tick"], canned["seq"] = inbox["tick"], canned["seq"] + 1
                self.put(encode(canned))
                return
            self.put(encode(outbox_message(self.robot.step(inbox))))


def run(cfg: NodeConfig) -> int:
    import zenoh

    from wire.zsession import client_config, open_session

    die_with_parent(cfg.parent_pid)
    stop = stop_event()
    robot = Robot(cfg.robot_id, robot_config(cfg.spec), cfg.spec.seed, leader=cfg.leader)
    heard = [time.monotonic()]  # when the world's status was last heard
    session = open_session(client_config(cfg.connect, cfg.zenoh_config))
    pub = session.declare_publisher(keys.robot_out(cfg.run, cfg.robot_id),
                                    congestion_control=zenoh.CongestionControl.BLOCK,
                                    express=False)  # batching is faster (docs/performance.md)
    handler = InboxHandler(cfg, robot, pub.put)

    def on_inbox(sample: zenoh.Sample) -> None:
        if not stop.is_set():
            handler(sample.payload.to_bytes())

    sub = session.declare_subscriber(keys.robot_in(cfg.run, cfg.robot_id), on_inbox)

    def on_status(sample: zenoh.Sample) -> None:
        try:
            event = decode_status(sample.payload.to_bytes())["event"]
        except WireError:
            return  # not a status of the world's: not a sign of it either
        heard[0] = time.monotonic()  # the world is there, even if it serves us nothing
        if event in ("done", "failed"):
            stop.set()

    status = session.declare_subscriber(keys.world_status(cfg.run), on_status)
    token = session.liveliness().declare_token(keys.alive_robot(cfg.run, cfg.robot_id))
    try:
        while not stop.wait(0.2):
            if time.monotonic() - max(handler.last_rx, heard[0]) > cfg.idle_timeout_s:
                print(f"robot {cfg.robot_id}: no inbox for {cfg.idle_timeout_s} s, "
                      "leaving", file=sys.stderr)
                return 3
    finally:
        for obj in (token, status, sub, pub):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        session.close()
    if handler.invalid or handler.stale:
        print(f"robot {cfg.robot_id}: {handler.invalid} invalid and {handler.stale} stale "
              "inboxes dropped", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
