"""The recorder process: one Rerun recording of a distributed run, from what crosses the bus.

It subscribes to the world's ground truth (`world/tick`: poses, the outboxes integrated, who
was in whose inbox, message counters), the world's status and the liveliness tokens,
rebuilds each tick's frame with `world.recording.tick_frame` (what the in-process engine
uses, so both recordings have the same entity paths) and writes one .rrd. Only this process
imports rerun (~93 MiB), so robot processes stay small, and it is the file's only writer.

Supervised by `launcher spawn` (--control-stdin): JSON lines on stdin add events
(`{"event": text, "level": "INFO"}`) and end the recording (`{"end": summary}`); stdin
closing ends it too. SIGINT is then left to the launcher (a terminal's Ctrl-C reaches the
whole process group; the launcher stops the run and sends the summary). Standalone (runs
across machines) it ends on the world's "done" or "failed" status, or on Ctrl-C / SIGTERM.
Either way it writes the file's footer before it exits; a SIGKILL loses at most the last
second (world.recording.FLUSH_EVERY_S).

    python -m world.recorder --spec DIR/spec.json --run RUN --connect tcp/127.0.0.1:7447 \
        --out DIR/run.rrd
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from model.geometry import L_D_M
from model.kinematics import DT_S
from model.routes import named_route
from model.spec import RunSpec
from wire import keys
from wire.messages import WireError, decode_truth
from wire.proc import die_with_parent
from wire.zsession import add_bus_arguments, add_spec_argument, check_bus_arguments, load_spec
from world.recording import FLUSH_EVERY_S, end_line, recording_config, tick_frame
from world.sensing import SENSOR_RANGE_M

END_WAIT_S = 3.0  # after the end message: how long to wait for the world's last ticks
IDLE_POLL_S = 0.2
RATE_WINDOW = 20  # ticks over which the recorded ticks/s is measured


@dataclass(frozen=True)
class RecorderConfig:
    spec: RunSpec
    run: str
    connect: str | None
    zenoh_config: Path | None
    out: Path
    command_line: str | None
    parent_pid: int | None
    control_stdin: bool

    @property
    def n(self) -> int:
        return self.spec.n


def parse(argv: list[str] | None) -> RecorderConfig:
    p = argparse.ArgumentParser(prog="world.recorder")
    add_bus_arguments(p)
    add_spec_argument(p)
    p.add_argument("--out", type=Path, required=True, help="the .rrd file to write")
    p.add_argument("--command-line", default=None, help="the run's command line, to log")
    p.add_argument("--control-stdin", action="store_true",
                   help="supervised: events and the end come as JSON lines on stdin")
    a = p.parse_args(argv)
    check_bus_arguments(p, a)
    return RecorderConfig(load_spec(p, a.spec), keys.check_run_id(a.run), a.connect,
                          a.zenoh_config, a.out, a.command_line, a.parent_pid,
                          a.control_stdin)


class TickLog:
    """Turns world/tick messages into frames: per-tick message counts from the world's
    cumulative counters, ticks/s from its clock; malformed ticks are counted and dropped."""

    def __init__(self, rec: Any, n: int, l_d_m: float) -> None:
        self.rec, self.n, self.l_d = rec, n, l_d_m
        self.prev = [0, 0, 0, 0, 0]
        self.walls: list[float] = []
        self.ticks = 0
        self.invalid = 0

    def on_tick(self, data: bytes) -> None:
        try:
            t = decode_truth(data, self.n)
            m = t["msgs"]
            delta = (m[1] - self.prev[1], m[2] - self.prev[2], m[3] - self.prev[3])
            walls = [*self.walls, t["wall_s"]][-RATE_WINDOW:]
            span = walls[-1] - walls[0]
            frame = tick_frame(t["tick"], t["poses"], t["rows"], t["det"],
                               self.l_d, delta, (len(walls) - 1) / span if span > 0 else math.nan,
                               t["present"])
        except (WireError, TypeError, ValueError, KeyError, IndexError) as exc:
            self.invalid += 1
            if self.invalid <= 3:
                print(f"recorder: dropped a world tick: {exc}", file=sys.stderr)
            return
        self.prev, self.walls = m, walls
        self.rec.add(frame)
        if t["user"]:
            self.rec.user_values(t["tick"], t["user"])
        self.ticks += 1


def liveliness_event(key: str, up: bool, world_done: bool) -> tuple[str, str] | None:
    """(text, level) for a token appearing or vanishing; None for our own token."""
    rid = keys.robot_id_of(key)
    sid = keys.shard_id_of(key) if "/alive/shard/" in key else None
    if rid is not None:
        who = f"robot {rid}"
    elif sid is not None:  # world shards (docs/scaling.md)
        who = f"world shard {sid}"
    elif key.endswith("/alive/world"):
        who = "world"  # its token goes as it ends: its exit is in the launcher's last line
    else:
        return None
    if up:
        return f"{who} up (on the bus)", "INFO"
    return f"{who} down (left the bus)", "WARN" if (rid is not None or sid is not None) \
        and not world_done else "INFO"


def status_event(st: dict[str, Any]) -> tuple[str, str] | None:
    """(text, level) for a world status message; progress reports are not events. Any kind
    of status not known here (faults, elections, ...) is logged as it comes."""
    kind = st.get("event")
    if kind == "progress":
        return None
    if kind == "ready":
        return f"world: every robot ready after {st.get('ready_s', 0):.2f} s, ticking", "INFO"
    if kind == "done":
        word = "interrupted" if st.get("interrupted") else "done"
        return f"world: {word} after {st.get('steps')} steps", "INFO"
    if kind == "failed":
        return f"world: failed ({st.get('reason')})", "ERROR"
    rest = ", ".join(f"{k} {v}" for k, v in st.items() if k not in ("event", "level"))
    return f"world: {kind}{': ' + rest if rest else ''}", str(st.get("level", "INFO"))


def run(cfg: RecorderConfig) -> int:
    die_with_parent(cfg.parent_pid)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN if cfg.control_stdin else
                  (lambda s, f: stop.set()))
    from world.recording import Recorder

    spec = cfg.spec
    conf = recording_config(spec, "distributed", cfg.command_line, run_id=cfg.run,
                            zygote=spec.processes.zygote, noop=spec.processes.noop)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    rec = Recorder(cfg.out, cfg.run, conf, spec.n, DT_S, named_route(spec.route),
                   SENSOR_RANGE_M, spec.record.inboxes)
    rec.event(f"start: {spec.n} robots, one process each (spawn), seed {spec.seed}, run "
              f"{cfg.run}", step=0)
    return _follow(cfg, rec, L_D_M, stop)


class Follower:
    """What the recorder does with each item the bus or the launcher hands it."""

    def __init__(self, rec: Any, cfg: RecorderConfig, l_d_m: float) -> None:
        self.rec, self.cfg = rec, cfg
        self.ticks = TickLog(rec, cfg.n, l_d_m)
        self.world_done = False
        self.summary: dict[str, Any] | None = None
        self.end_by: float | None = None  # monotonic deadline once the end is known
        self.cpu0 = time.process_time()  # after the imports: what recording itself costs

    def handle(self, kind: str, item: Any) -> None:
        if kind == "tick":
            self.ticks.on_tick(item)
        elif kind == "status":
            st = _json(item)
            # faults: logged at their step, once (summary.json lists them again at the end)
            done = st is not None and st.get("event") == "fault" and self.rec.fault(st)
            ev = status_event(st) if st is not None and not done else None
            if ev is not None:
                self.rec.event(ev[0], level=ev[1])
            if st is not None and st.get("event") in ("done", "failed"):
                self.world_done = True
                if not self.cfg.control_stdin:
                    self.end_by = time.monotonic() + 0.5
        elif kind == "alive":
            key, up = item
            ev = liveliness_event(key, up, self.world_done)
            if ev is not None:
                self.rec.event(ev[0], level=ev[1])
        elif kind == "ctl":
            self._control(_json(item))
        elif kind == "eof" and self.end_by is None:
            self.end_by = time.monotonic() + END_WAIT_S

    def _control(self, msg: dict[str, Any] | None) -> None:
        if msg is None:
            return
        if "end" in msg:
            self.summary = msg["end"] if isinstance(msg["end"], dict) else {}
            self.end_by = time.monotonic() + END_WAIT_S
        elif "event" in msg:
            self.rec.event(str(msg["event"]), level=str(msg.get("level", "INFO")))

    def ended(self) -> bool:
        return self.end_by is not None and (self.world_done or time.monotonic() > self.end_by)

    def close(self) -> None:
        if self.ticks.invalid:
            self.rec.event(f"recorder: {self.ticks.invalid} malformed world ticks dropped",
                           level="WARN")
        cpu = time.process_time() - self.cpu0
        self.rec.event(f"recorder: {self.ticks.ticks} ticks recorded, {cpu:.2f} s CPU while "
                       f"recording ({1e3 * cpu / max(self.ticks.ticks, 1):.2f} ms a tick)")
        if self.summary:
            self.rec.close(end_line(self.summary), self.summary)
        else:
            self.rec.close(f"end: recorder stopped, {self.ticks.ticks} ticks recorded")


def _follow(cfg: RecorderConfig, rec: Any, l_d_m: float, stop: threading.Event) -> int:
    import zenoh

    from wire.zsession import client_config, open_session

    q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
    session = open_session(client_config(cfg.connect, cfg.zenoh_config))
    subs = [
        session.declare_subscriber(keys.world_tick(cfg.run),
                                   lambda s: q.put(("tick", s.payload.to_bytes()))),
        session.declare_subscriber(keys.world_status(cfg.run),
                                   lambda s: q.put(("status", s.payload.to_bytes()))),
        session.liveliness().declare_subscriber(
            keys.all_alive(cfg.run), lambda s: q.put(
                ("alive", (str(s.key_expr), s.kind == zenoh.SampleKind.PUT))), history=True),
    ]
    token = session.liveliness().declare_token(keys.alive_recorder(cfg.run))
    if cfg.control_stdin:
        threading.Thread(target=_read_stdin, args=(q,), daemon=True).start()
    f = Follower(rec, cfg, l_d_m)
    try:
        while not stop.is_set() and not f.ended():
            try:
                f.handle(*q.get(timeout=IDLE_POLL_S))
            except queue.Empty:
                if (rec.buf or rec.robot_buf) and \
                        time.monotonic() - rec.last_flush > FLUSH_EVERY_S:
                    rec.flush()
        while True:  # what is still queued
            try:
                f.handle(*q.get_nowait())
            except queue.Empty:
                break
    finally:
        for obj in (token, *subs):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - the router may be gone already
                pass
        session.close()
    f.close()
    return 0


def _json(data: bytes | str) -> dict[str, Any] | None:
    try:
        obj = json.loads(data)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def _read_stdin(q: queue.SimpleQueue[tuple[str, Any]]) -> None:
    for line in sys.stdin:
        q.put(("ctl", line))
    q.put(("eof", None))


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    raise SystemExit(main())
