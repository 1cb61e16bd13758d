"""The world process: ground truth behind a Zenoh session, lockstep or real-time.

Each tick it publishes to every live robot its own inbox (its detections and the broadcasts
of exactly the robots it senses), collects one outbox per robot, integrates, scores ground
truth (RunLog) and publishes the tick's truth for observers and recorders. Liveliness tokens
tell it which robot processes exist. Malformed, foreign or spoofed outboxes are counted and
dropped (an outbox is accepted only on the key of the robot it names, for a tick whose inbox
went out, and only the first one per robot and tick: later ones count as duplicates).

Faults (the spec's plan, world/faults.py): the world applies the plan with the same
FaultRunner as the in-process engine, so it never waits for a robot the plan crashed or
paused and a lockstep fault run stays reproducible; the process-level actions (SIGKILL,
SIGSTOP, SIGCONT, a fresh robot process, a bad actor's burst) go as JSON lines to the
launcher over a private pipe (`--control-fd`), never over the bus, where anyone could
forge them. At a restart the world waits for the fresh robot's liveliness token.

    python -m world.node --spec DIR/spec.json --run RUN --connect tcp/127.0.0.1:7447 --out DIR
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from model.spec import RunSpec
from wire import keys
from wire.messages import WireError, outbox_rows, truth_message, user_values
from wire.proc import die_with_parent, stop_event
from wire.status import decode_status, encode_status
from wire.zsession import add_bus_arguments, add_spec_argument, check_bus_arguments, load_spec
from world.faults import PROCESS_KINDS, describe_event
from world.lockstep import Counters, Liveness, Mailbox, Outbox, Scoring, TickLoop, message_counts

LOCKSTEP_DEADLINE_S = 5.0  # lockstep: a live robot silent this long is skipped for the tick
STATUS_EVERY_TICKS = 10
CPU_WARM_TICKS = 10  # the world's CPU per tick (summary timing) is measured from here
MIN_ANSWER_PERIODS = 0.5  # real time: the robots get at least this many periods to answer
EXPRESS = False  # express=True costs ~100 us per put (no batching): N = 21 no-op 170 -> 250 t/s


@dataclass(frozen=True)
class WorldNodeConfig:
    spec: RunSpec
    run: str
    connect: str | None
    zenoh_config: Path | None
    out: Path | None
    ready_timeout_s: float
    parent_pid: int | None
    wait_recorder: bool = False  # also wait for the recorder's token before the first tick
    control_fd: int | None = None  # pipe to the launcher for process-level fault actions
    endpoint_fd: int | None = None  # the world is the run's router: its endpoint goes here


def parse(argv: list[str] | None) -> WorldNodeConfig:
    p = argparse.ArgumentParser(prog="world.node")
    add_bus_arguments(p)
    add_spec_argument(p)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--ready-timeout", type=float, default=30.0)
    p.add_argument("--wait-recorder", action="store_true",
                   help="start ticking only once the recorder (world.recorder) is on the bus")
    p.add_argument("--control-fd", type=int, default=None,
                   help="pipe to the launcher for process-level fault actions")
    p.add_argument("--endpoint-fd", type=int, default=None,
                   help="--zenoh-config is a router's (the world is the run's router): write "
                   "the tcp endpoint it listens on to this pipe")
    a = p.parse_args(argv)
    check_bus_arguments(p, a)
    if a.endpoint_fd is not None and a.zenoh_config is None:
        p.error("--endpoint-fd needs --zenoh-config (a router's config)")
    return WorldNodeConfig(load_spec(p, a.spec), keys.check_run_id(a.run), a.connect,
                           a.zenoh_config, a.out, a.ready_timeout, a.parent_pid,
                           a.wait_recorder, a.control_fd, a.endpoint_fd)


class Control:
    """The world's half of the private pipe to the launcher: one JSON line per action."""

    def __init__(self, fd: int | None) -> None:
        self.f = None if fd is None else open(fd, "w", buffering=1)  # noqa: SIM115

    def send(self, ev: dict[str, Any]) -> bool:
        if self.f is None:
            return False
        try:
            self.f.write(json.dumps(ev) + "\n")
            return True
        except OSError:
            return False

    def close(self) -> None:
        if self.f is not None:
            try:
                self.f.close()
            except OSError:
                pass


class BusExchange:
    """The world's Exchange (world/lockstep.py): inboxes out on each robot's key, outboxes
    back through the Mailbox; process-level faults go to the launcher's pipe."""

    def __init__(self, cfg: WorldNodeConfig, session: Any, ids: list[int], stop: Any,
                 status: Any) -> None:
        import zenoh

        self.cfg, self.stop, self.status = cfg, stop, status
        self.counters = Counters()
        self.mail = Mailbox(self.counters, cfg.spec.n, cfg.run, user=cfg.spec.control.user)
        self.controller_errors: list[dict[str, Any]] = []  # robot/i/status reports
        self.liveness = Liveness(cfg.spec.n)
        self.tick_now = 0
        self.control = Control(cfg.control_fd)
        rate = cfg.spec.clock.rate_hz
        self.period = None if rate is None else 1.0 / rate
        self.next_tick = time.monotonic()
        self.after_publish: Callable[[], None] | None = None  # run after each tick's puts
        self.timeline = Timeline()
        block = zenoh.CongestionControl.BLOCK
        self.pubs = {i: session.declare_publisher(keys.robot_in(cfg.run, i),
                                                  congestion_control=block, express=EXPRESS)
                     for i in ids}

    def on_outbox(self, key: str, data: bytes) -> None:
        line = self.mail.on_sample(key, data)
        if line is not None:  # each kind once; the counts are in summary.json
            print(f"world: {line}", file=sys.stderr)

    def on_robot_status(self, key: str, data: bytes) -> None:
        """A robot's controller failed (it exits next): kept for the summary, said once.
        Only a report on the robot's own key, naming itself, counts."""
        rid = keys.robot_id_of(key, self.cfg.run)
        try:
            st = decode_status(data)
        except WireError:
            return
        if st["event"] != "controller_error" or st["id"] != rid:
            return
        err = {"id": st["id"], "tick": st["tick"], "reason": st["reason"]}
        with self.mail.cond:
            if err in self.controller_errors:
                return
            self.controller_errors.append(err)
        print(f"world: robot {rid}: controller error at tick {st['tick']}: {st['reason']}",
              file=sys.stderr)

    def live(self) -> set[int]:
        return self.liveness()

    def on_fault(self, tick: int, ev: dict[str, Any]) -> None:
        if ev["kind"] in PROCESS_KINDS:
            self._act(ev)
        else:
            self.status("fault", **ev)

    def _act(self, ev: dict[str, Any]) -> None:
        """Carry out a process-level fault: tell the launcher; at a restart, wait for the
        fresh robots' liveliness tokens (lockstep must not step them before they listen);
        at a resume, for the tokens of the resumed robots whose lease expired while they
        were stopped (a pause longer than wire.zsession.LEASE_MS: their session comes
        back and declares them again)."""
        live = self.liveness
        ups = {i: live.up_count(i) for i in ev["ids"]}
        ev["detail"]["signalled"] = self.control.send(ev)
        self.status("fault", **ev)
        print(f"world: {describe_event(ev)}", file=sys.stderr)
        if ev["kind"] not in ("restart", "resume") or not ev["detail"]["signalled"]:
            return

        def missing() -> list[int]:
            if ev["kind"] == "resume":
                return sorted(set(ev["ids"]) - live())
            return [i for i in ev["ids"] if live.up_count(i) <= ups[i]]

        deadline = time.monotonic() + self.cfg.ready_timeout_s
        while missing() and not self.stop.is_set():
            if time.monotonic() > deadline:
                ev["detail"]["not_up"] = missing()
                print(f"world: {ev['kind']} of robots {ev['detail']['not_up']}: not up",
                      file=sys.stderr)
                return
            time.sleep(0.005)

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Outbox]:
        t_open = time.monotonic()
        self.mail.open(tick)
        for i, data in inboxes.items():
            self.pubs[i].put(data)
            self.counters.sent += 1
        t_sent = time.monotonic()
        if self.after_publish is not None:  # the previous tick's scoring, while robots work
            self.after_publish()
        alive = set(inboxes)
        if self.period is None:
            self.mail.wait_all(tick, alive, self.liveness,
                               time.monotonic() + LOCKSTEP_DEADLINE_S)
        else:
            now = time.monotonic()
            # the schedule, except after a stall (the world descheduled, a slow tick): then
            # re-anchor instead of firing the missed ticks back to back, which would give
            # the robots no time to answer them (every one of them a late tick)
            self.next_tick = max(self.next_tick + self.period,
                                 now + MIN_ANSWER_PERIODS * self.period)
            time.sleep(max(0.0, self.next_tick - now))
        t_take = time.monotonic()
        outs = self.mail.take(tick, realtime=self.period is not None,
                              alive=alive & self.liveness())
        missing = self.counters.tally(tick, alive, outs)
        self.timeline.add(t_open, t_sent, self.mail.last_answer(tick), t_take)
        if missing:
            self.timeline.late.append([tick, missing])
        return outs

    def undeclare(self) -> None:
        self.control.close()
        for pub in self.pubs.values():
            try:
                pub.undeclare()
            except Exception:  # noqa: BLE001
                pass


class Timeline:
    """Where each tick's time went, on the world's clock: the gap from the previous tick's
    integration to this one's first inbox (integration, faults, sensing, encoding), the
    puts of the inboxes, the last outbox filed in time, and the window the robots had (first
    inbox to integration). summary.json `timeline`: p50 / p90 / max of each, in ms, and
    `late`: [tick, robots missing] of each late tick (the first LATE_LISTED)."""

    LATE_LISTED = 2000

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, float, float]] = []
        self.prev_take: float | None = None
        self.late: list[list[int]] = []

    def add(self, t_open: float, t_sent: float, t_last: float | None, t_take: float) -> None:
        gap = math.nan if self.prev_take is None else t_open - self.prev_take
        last = math.nan if t_last is None else t_last - t_open
        self.rows.append((gap, t_sent - t_open, last, t_take - t_open))
        self.prev_take = t_take

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for j, name in enumerate(("gap_ms", "publish_ms", "last_answer_ms", "window_ms")):
            xs = sorted(1e3 * r[j] for r in self.rows if r[j] == r[j])
            out[name] = {"p50": _q(xs, 0.5), "p90": _q(xs, 0.9),
                         "max": xs[-1] if xs else None}
        out["late"] = self.late[:self.LATE_LISTED]
        return out


def _q(xs: list[float], p: float) -> float | None:
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else None


REPORT_DEADLINE_S = 60.0  # shards: a tick's reports from every shard, or the run ends
DOWN_GRACE_S = 10.0  # a shard's token gone this long (not back, no report): it failed


class ShardFailureError(RuntimeError):
    """A shard died or went silent: the run ends at this tick (summary `shard_failure`)."""


class ShardExchange(BusExchange):
    """The coordinator's Exchange with world shards (docs/scaling.md): tick k's control
    message out, the K shards' reports back, put together as one world's outboxes by
    world/sharding.py's `Coordinator`. Liveness, faults and the launcher's pipe are the
    one world's (BusExchange)."""

    remote_inboxes = True  # the shards build the inboxes (world/lockstep.py TickLoop.step)

    def __init__(self, cfg: WorldNodeConfig, session: Any, world: Any, stop: Any,
                 status: Any) -> None:
        import zenoh

        from world.sharding import Coordinator

        super().__init__(cfg, session, [], stop, status)
        self.k = cfg.spec.processes.shards
        self.coord = Coordinator(cfg.spec, world)
        self.cond = threading.Condition()
        self.reports: dict[int, dict[int, dict[str, Any]]] = {}
        self.shards_up: set[int] = set()
        self.shards_seen: set[int] = set()
        self.bad_reports = 0
        self.failure: dict[str, Any] | None = None
        self.ctl_pub = session.declare_publisher(keys.shard_ctl(cfg.run),
                                                 congestion_control=zenoh.CongestionControl.BLOCK)

    def on_report(self, key: str, data: bytes) -> None:
        from wire.shardmsg import decode_shard

        try:
            rep = decode_shard(data, "report")
            if keys.shard_id_of(key, self.cfg.run) != rep["from"] or not 0 <= rep["from"] < self.k:
                raise WireError("report on a foreign key")
        except WireError:
            with self.cond:
                self.bad_reports += 1
            return
        with self.cond:
            self.reports.setdefault(rep["tick"], {})[rep["from"]] = rep
            self.cond.notify_all()

    def on_shard_token(self, key: str, put: bool) -> None:
        sid = keys.shard_id_of(key, self.cfg.run)
        if sid is None or not 0 <= sid < self.k:
            return
        with self.cond:
            if put:
                self.shards_up.add(sid)
                self.shards_seen.add(sid)
            else:
                self.shards_up.discard(sid)
            self.cond.notify_all()

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Outbox]:
        from wire.messages import decode_outbox
        from wire.shardmsg import encode_shard

        ctl = self.coord.control(tick, set(inboxes))
        self.ctl_pub.put(encode_shard("ctl", ctl))
        deadline = time.monotonic() + REPORT_DEADLINE_S
        down_since: float | None = None
        with self.cond:
            while len(self.reports.get(tick, {})) < self.k:
                down = sorted(self.shards_seen - self.shards_up)
                now = time.monotonic()
                if not down:  # a token can flap (a starved session): only a lasting loss counts
                    down_since = None
                elif down_since is None:  # its last report may still be on its way
                    down_since = now
                left = deadline - now
                if (down_since is not None and now - down_since > DOWN_GRACE_S) \
                        or left <= 0 or self.stop.is_set():
                    missing = sorted(set(range(self.k)) - set(self.reports.get(tick, {})))
                    why = "stopped" if self.stop.is_set() and not down else (
                        "its liveliness token went: the process ended or lost the bus"
                        if down else
                        f"no report in {REPORT_DEADLINE_S:.0f} s")
                    self.failure = {"tick": tick, "shards": down or missing, "reason": why}
                    raise ShardFailureError(f"shard {(down or missing)} at tick {tick}: {why}")
                self.cond.wait(timeout=min(left, 0.05))
            reports = self.reports.pop(tick)

        def decode(data: bytes, i: int) -> Outbox:
            return decode_outbox(data, expect_id=i)

        outs = self.coord.assemble(tick, reports, decode)
        tot = self.coord.counters_total()
        for name in ("sent", "delivered", "late", "invalid", "duplicate", "missed",
                     "late_ticks"):
            setattr(self.counters, name, int(tot.get(name, 0)))
        self.counters.invalid_reasons = dict(tot.get("invalid_reasons", {}))
        return outs

    def messages(self) -> dict[str, Any]:
        d = asdict(self.counters)
        d["invalid"] += self.bad_reports
        d["late_ticks"] = int(self.coord.counters_total().get("late_ticks", 0))
        return d

    def undeclare(self) -> None:
        super().undeclare()
        try:
            self.ctl_pub.undeclare()
        except Exception:  # noqa: BLE001
            pass


class TruthSink:
    """A tick's ground truth on world/tick, for the recorder and observers."""

    def __init__(self, pub: Any, ex: BusExchange) -> None:
        self.pub, self.ex, self.t0 = pub, ex, time.perf_counter()

    def counts(self) -> tuple[list[int], float]:
        """The message counters and seconds since the first tick, as of now."""
        c = self.ex.counters
        return [c.sent, c.delivered, c.late, c.invalid, c.missed], time.perf_counter() - self.t0

    def tick(self, s: Scoring, counts: tuple[list[int], float]) -> None:
        """Tick s.k's truth, with the `counts` taken when it was integrated."""
        self.pub.put(truth_message(
            s.k, s.t_s, s.poses, s.alive, outbox_rows(s.outs), s.inbox_ids, counts[0],
            counts[1], [i for i in range(len(s.present)) if not s.present[i]],
            user_values(s.outs) if self.ex.cfg.spec.control.user else None))


def run(cfg: WorldNodeConfig) -> int:
    import zenoh

    from wire.zsession import client_config, open_session

    die_with_parent(cfg.parent_pid)
    stop = stop_event()
    spec = cfg.spec
    loop = TickLoop(spec, cfg.out, "distributed")
    session = open_session(client_config(cfg.connect, cfg.zenoh_config))
    if cfg.endpoint_fd is not None:  # the run's router: tell the launcher where it listens
        _tell_endpoint(cfg.endpoint_fd, session)
    block = zenoh.CongestionControl.BLOCK
    status_pub = session.declare_publisher(keys.world_status(cfg.run), congestion_control=block)

    def status(event: str, **extra: Any) -> None:
        status_pub.put(encode_status(event, **extra))

    sharded = spec.processes.shards > 1
    ex = ShardExchange(cfg, session, loop.world, stop, status) if sharded \
        else BusExchange(cfg, session, loop.world.ids, stop, status)
    truth_pub = session.declare_publisher(keys.world_tick(cfg.run), congestion_control=block)
    if isinstance(ex, ShardExchange):
        sx = ex
        subs = [session.declare_subscriber(keys.all_shard_reports(cfg.run), lambda s: sx.on_report(
                    str(s.key_expr), s.payload.to_bytes())),
                session.liveliness().declare_subscriber(
                    keys.all_alive_shards(cfg.run), lambda s: sx.on_shard_token(
                        str(s.key_expr), s.kind == zenoh.SampleKind.PUT), history=True)]
    else:
        subs = [session.declare_subscriber(keys.all_robot_out(cfg.run), lambda s: ex.on_outbox(
            str(s.key_expr), s.payload.to_bytes()))]
    subs += [
        session.declare_subscriber(keys.all_robot_status(cfg.run), lambda s: ex.on_robot_status(
            str(s.key_expr), s.payload.to_bytes())),
        session.liveliness().declare_subscriber(
            keys.all_alive_robots(cfg.run), lambda s: ex.liveness.on_sample(
                str(s.key_expr), s.kind == zenoh.SampleKind.PUT, ex.tick_now), history=True),
    ]
    recorder_up = threading.Event()  # --- recording (docs/recording.md) ---
    if cfg.wait_recorder:
        subs.append(session.liveliness().declare_subscriber(
            keys.alive_recorder(cfg.run), lambda s: recorder_up.set()
            if s.kind == zenoh.SampleKind.PUT else None, history=True))
    else:
        recorder_up.set()
    token = session.liveliness().declare_token(keys.alive_world(cfg.run))
    try:
        ready_s = _wait_ready(cfg, ex, recorder_up, stop, status)
        if ready_s is None:
            return 2
        return _tick(cfg, loop, ex, TruthSink(truth_pub, ex), stop, status, ready_s)
    finally:
        if cfg.endpoint_fd is not None:  # the bus goes with this session: let it drain
            _linger(ex, stop)
        ex.undeclare()
        for obj in (token, *subs, truth_pub, status_pub):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001
                pass
        session.close()


ROUTER_LINGER_S = 2.0  # the world as router: at most this long for the robots to leave


def _tell_endpoint(fd: int, session: Any) -> None:
    from wire.zsession import bound_endpoint

    with open(fd, "w") as f:
        f.write(bound_endpoint(session) + "\n")


def _linger(ex: BusExchange, stop: Any) -> None:
    """The world is the run's router: before its session (the bus) closes, let what it
    published last (the "done", the last truth) reach everyone. The robots leave on the
    "done": once their tokens are gone (or ROUTER_LINGER_S), the recorder and the launcher,
    served in the same rounds, have had theirs too."""
    deadline = time.monotonic() + ROUTER_LINGER_S
    while ex.live() and time.monotonic() < deadline and not stop.is_set():
        time.sleep(0.01)
    time.sleep(0.05)


def _wait_ready(cfg: WorldNodeConfig, ex: BusExchange, recorder_up: threading.Event,
                stop: Any, status: Any) -> float | None:
    """Seconds until every robot (and the recorder) is on the bus; None: not in time."""
    t_start = time.monotonic()
    n = cfg.spec.n

    def shards_missing() -> list[int]:
        if not isinstance(ex, ShardExchange):
            return []
        with ex.cond:
            return sorted(set(range(ex.k)) - ex.shards_up)

    while (len(ex.live()) < n or not recorder_up.is_set() or shards_missing()) \
            and not stop.is_set():
        if time.monotonic() - t_start > cfg.ready_timeout_s:
            missing = sorted(set(range(n)) - ex.live())
            listed = f"{missing}" if len(missing) <= 20 else \
                f"[{', '.join(map(str, missing[:20]))}, ...] ({len(missing)} of {n})"
            who = f"robots {listed}" if missing else (  # a status reason is <= 1000 chars
                f"shards {shards_missing()}" if shards_missing() else "the recorder")
            print(f"world: {who} not up after {cfg.ready_timeout_s} s", file=sys.stderr)
            status("failed", reason=f"{who} not ready", missing=missing)
            return None
        time.sleep(0.01)
    ready_s = time.monotonic() - t_start
    status("ready", ready_s=ready_s)
    return ready_s


def _tick(cfg: WorldNodeConfig, loop: TickLoop, ex: BusExchange, sink: TruthSink,
          stop: Any, status: Any, ready_s: float) -> int:
    """The run's ticks on the one loop; then summary.json and the world's "done". Tick k
    is scored, and its truth published, once tick k + 1's inboxes are out (see
    `TickLoop.step_deferred`): the robots' window is the period less the integration and
    the next inboxes only."""
    spec = cfg.spec
    t0 = time.perf_counter()
    pending: list[tuple[Scoring, tuple[list[int], float]]] = []  # integrated, not scored

    def score() -> None:
        while pending:
            s, counts = pending.pop()
            s()
            sink.tick(s, counts)

    ex.after_publish = score
    cpu0: tuple[int, float] | None = None  # (tick, process CPU s) from tick CPU_WARM_TICKS
    for k in range(spec.steps):
        if stop.is_set():
            break
        if k == CPU_WARM_TICKS:
            cpu0 = (k, time.process_time())
        ex.tick_now = k
        try:
            pending.append((loop.step_deferred(k, ex), sink.counts()))
        except ShardFailureError as exc:
            print(f"world: {exc}; ending the run", file=sys.stderr)
            break
        if isinstance(ex, ShardExchange):  # the shards publish the inboxes: score now
            score()
        if k % STATUS_EVERY_TICKS == 0 or k == spec.steps - 1:
            if k == spec.steps - 1:
                score()
            err = loop.last_error  # of the tick scored last: k - 1 (k at the end)
            wall = time.perf_counter() - t0
            status("progress", step=k + 1, steps=spec.steps, sim_time_s=loop.world.t_s,
                   mean_error_m=None if err != err else err,
                   ticks_per_s=(k + 1) / wall if wall > 0 else 0.0,
                   late_ticks=ex.counters.late_ticks)
    score()  # the last tick integrated, if a stop came first
    wall = time.perf_counter() - t0
    done = loop.done
    with ex.liveness.lock:
        lv = list(ex.liveness.events)
    extra: dict[str, Any] = {"messages": message_counts(ex.counters, ex.mail),
                             "liveliness_events": lv, **_controller_errors(spec, ex),
                             "timeline": ex.timeline.summary()}
    if isinstance(ex, ShardExchange):  # world shards: docs/scaling.md
        extra["messages"] = ex.messages()
        extra["sharding"] = ex.coord.summary()
        if ex.failure is not None:
            extra["shard_failure"] = ex.failure
        links = ex.coord.links_total()
        if links is not None and loop.runner.links is not None:
            loop.runner.links.counters.update(links)
    timing = {"steps_per_s": done / wall if wall > 0 else 0.0, "wall_s": wall,
              "ready_s": ready_s}
    if cpu0 is not None and done > cpu0[0]:  # this process's CPU per tick, steady state
        timing["cpu_ms_per_tick"] = 1000.0 * (time.process_time() - cpu0[1]) / (done - cpu0[0])
    loop.summary(timing, extra)
    status("done", steps=done, interrupted=done < spec.steps)
    if isinstance(ex, ShardExchange) and ex.failure is not None:
        return 3
    return 0 if done == spec.steps else 130


def _controller_errors(spec: RunSpec, ex: BusExchange) -> dict[str, Any]:
    """summary.json `controller_errors` of a user controller's run (docs/controllers.md)."""
    if not spec.control.user:
        return {}
    with ex.mail.cond:
        return {"controller_errors": sorted(ex.controller_errors,
                                            key=lambda e: (e["tick"], e["id"]))}


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    raise SystemExit(main())
