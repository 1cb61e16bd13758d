"""The world process: ground truth behind a Zenoh session, lockstep or real-time.

Each tick it publishes to every live robot its own inbox (its detections and the broadcasts
of exactly the robots it senses), collects one outbox per robot, integrates, scores ground
truth (RunLog) and publishes the tick's truth for observers and recorders. Liveliness tokens
tell it which robot processes exist. Malformed, foreign or spoofed outboxes are counted and
dropped (an outbox is accepted only on the key of the robot it names, for a tick whose inbox
went out, and only the first one per robot and tick: later ones count as duplicates).

Faults (`--faults FILE`, world/faults.py): the world applies the plan with the same
FaultRunner as the in-process engine, so it never waits for a robot the plan crashed or
paused and a lockstep fault run stays reproducible; the process-level actions (SIGKILL,
SIGSTOP, SIGCONT, a fresh robot process, a bad actor's burst) go as JSON lines to the
launcher over a private pipe (`--control-fd`), never over the bus, where anyone could
forge them. At a restart the world waits for the fresh robot's liveliness token.

    python -m world.node --run RUN --connect tcp/127.0.0.1:7447 --n 11 --steps 1000 --out DIR
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agents.robot import BEHAVIOURS, TUNINGS, make_config
from agents.route import ROUTE_NAMES
from wire import keys
from wire.messages import WireError, decode_outbox, outbox_rows, truth_message
from wire.proc import die_with_parent, stop_event
from wire.zsession import add_bus_arguments, check_bus_arguments
from world import faultmetrics
from world.faults import PROCESS_KINDS, FaultPlan, FaultRunner, describe_event
from world.runlog import RunLog, write_summary
from world.world import World, WorldConfig

LOCKSTEP_DEADLINE_S = 5.0  # lockstep: a live robot silent this long is skipped for the tick
STATUS_EVERY_TICKS = 10
EXPRESS = False  # express=True costs ~100 us per put (no batching): N = 21 no-op 170 -> 250 t/s


@dataclass(frozen=True)
class WorldNodeConfig:
    run: str
    connect: str | None
    zenoh_config: Path | None
    n: int
    steps: int
    seed: int
    route: str
    behaviour: str
    tuning: str
    error_filter: float
    rate_hz: float | None
    out: Path | None
    ready_timeout_s: float
    parent_pid: int | None
    wait_recorder: bool = False  # also wait for the recorder's token before the first tick
    faults: FaultPlan = field(default_factory=FaultPlan)
    control_fd: int | None = None  # pipe to the launcher for process-level fault actions


@dataclass
class Counters:
    sent: int = 0  # inboxes published
    delivered: int = 0  # valid outboxes applied at their own tick
    late: int = 0  # valid outboxes that arrived after their tick was integrated
    invalid: int = 0  # malformed, wrong schema, wrong key, non-finite, oversized
    duplicate: int = 0  # a second outbox for one robot and tick (the first one counts)
    missed: int = 0  # (robot, tick) pairs integrated without that robot's outbox
    late_ticks: int = 0  # ticks integrated while some live robot's outbox was missing
    invalid_reasons: dict[str, int] = field(default_factory=dict)


TICK_WINDOW = 10  # an outbox for a tick beyond the current one + this is refused


class Mailbox:
    """Thread-safe store of the outboxes the zenoh callback thread receives. Refused (counted
    invalid): undecodable, an id outside 0..n-1 or not the one in its key, and ticks more
    than TICK_WINDOW ahead (they would pile up and shadow the robot's real outboxes)."""

    def __init__(self, counters: Counters, n: int, run: str) -> None:
        self.n, self.run = n, run
        self.cond = threading.Condition()
        self.by_tick: dict[int, dict[int, dict[str, Any]]] = {}
        self.latest: dict[int, dict[str, Any]] = {}
        self.integrated = -1  # last tick integrated
        self.opened = -1  # last tick whose inboxes went out: no honest outbox is ahead of it
        self.c = counters
        self.conflicts: dict[int, int] = {}  # robot id -> duplicate outboxes on its key

    def on_sample(self, key: str, data: bytes) -> None:
        rid = keys.robot_id_of(key, self.run)
        try:
            if rid is None or rid >= self.n:
                raise WireError(f"no robot of this run publishes on {key}")
            out = decode_outbox(data, expect_id=rid)
            if out["tick"] > self.integrated + 1 + TICK_WINDOW:
                raise WireError(f"tick {out['tick']} is too far ahead")
            if out["tick"] > self.opened:
                raise WireError(f"tick ahead of the open tick: {out['tick']} > {self.opened}")
        except WireError as exc:
            with self.cond:
                self.c.invalid += 1
                reason = str(exc).split(":")[0][:60]
                self.c.invalid_reasons[reason] = self.c.invalid_reasons.get(reason, 0) + 1
                first = self.c.invalid_reasons[reason] == 1
            if first:  # log each kind once; the counts are in summary.json
                print(f"world: dropped a message on {key}: {exc}", file=sys.stderr)
            return
        with self.cond:
            if out["tick"] <= self.integrated:
                self.c.late += 1
            elif out["id"] in self.by_tick.setdefault(out["tick"], {}):
                self.c.duplicate += 1  # keys are not authenticated: docs/faults.md
                self.conflicts[out["id"]] = self.conflicts.get(out["id"], 0) + 1
                return
            else:
                self.by_tick[out["tick"]][out["id"]] = out
            prev = self.latest.get(out["id"])
            if prev is None or prev["tick"] < out["tick"]:
                self.latest[out["id"]] = out
            self.cond.notify_all()

    def wait_all(self, tick: int, want: set[int], live: Any, deadline: float) -> None:
        """Block until every robot in want & live() answered `tick`, or the deadline."""
        with self.cond:
            while True:
                got = self.by_tick.get(tick, {})
                if all(i in got for i in want & live()):
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                self.cond.wait(timeout=min(left, 0.05))

    def open(self, tick: int) -> None:
        with self.cond:
            self.opened = tick

    def take(self, tick: int, realtime: bool, alive: set[int]) -> dict[int, dict[str, Any]]:
        """The outboxes integrated at `tick` from the robots in `alive` (sent an inbox and
        live): exact-tick ones; in real-time mode a live robot without one keeps its latest
        earlier command for up to TICK_WINDOW ticks (a late command applies next tick); a
        robot that is gone stands still and says nothing."""
        with self.cond:
            outs = {i: o for i, o in self.by_tick.pop(tick, {}).items() if i in alive}
            if realtime:
                for i, out in self.latest.items():
                    if i not in outs and i in alive and tick - TICK_WINDOW <= out["tick"] < tick:
                        outs[i] = out
            self.c.delivered += sum(1 for o in outs.values() if o["tick"] == tick)
            self.integrated = tick
            for t in [t for t in self.by_tick if t <= tick]:
                del self.by_tick[t]
            return outs


class Liveness:
    def __init__(self, n: int) -> None:
        self.n = n
        self.lock = threading.Lock()
        self.alive: set[int] = set()
        self.events: list[dict[str, Any]] = []
        self.seen: set[int] = set()
        self.ups: dict[int, int] = {}  # robot id -> liveliness tokens seen appear

    def on_sample(self, key: str, put: bool, tick: int) -> None:
        rid = keys.robot_id_of(key)  # the subscription is already limited to this run
        if rid is None or not 0 <= rid < self.n:
            return
        with self.lock:
            if put:
                self.alive.add(rid)
                self.seen.add(rid)
                self.ups[rid] = self.ups.get(rid, 0) + 1
            else:
                self.alive.discard(rid)
            self.events.append({"tick": tick, "robot": rid, "event": "up" if put else "down"})

    def __call__(self) -> set[int]:
        with self.lock:
            return set(self.alive)

    def up_count(self, rid: int) -> int:
        with self.lock:
            return self.ups.get(rid, 0)


def parse(argv: list[str] | None) -> WorldNodeConfig:
    p = argparse.ArgumentParser(prog="world.node")
    add_bus_arguments(p)
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--route", choices=ROUTE_NAMES, default="straight")
    p.add_argument("--behaviour", choices=BEHAVIOURS, default="formation")
    p.add_argument("--tuning", choices=TUNINGS, default="bso")
    p.add_argument("--error-filter", type=float, default=1.0)
    p.add_argument("--rate", type=float, default=None, help="real-time ticks per second")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--ready-timeout", type=float, default=30.0)
    p.add_argument("--wait-recorder", action="store_true",
                   help="start ticking only once the recorder (world.recorder) is on the bus")
    p.add_argument("--faults", type=Path, default=None,
                   help="fault plan as JSON (FaultPlan.to_json; the launcher writes it)")
    p.add_argument("--control-fd", type=int, default=None,
                   help="pipe to the launcher for process-level fault actions")
    a = p.parse_args(argv)
    if not 0 < a.error_filter <= 1:
        p.error(f"--error-filter must be in (0, 1], got {a.error_filter}")
    check_bus_arguments(p, a)
    plan = FaultPlan() if a.faults is None else FaultPlan.from_json(a.faults.read_text())
    return WorldNodeConfig(keys.check_run_id(a.run), a.connect, a.zenoh_config, a.n, a.steps,
                           a.seed, a.route, a.behaviour, a.tuning, a.error_filter, a.rate, a.out,
                           a.ready_timeout, a.parent_pid, a.wait_recorder,
                           plan.check(a.n, a.steps), a.control_fd)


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


def run(cfg: WorldNodeConfig) -> int:
    import zenoh

    from wire.zsession import client_config, open_session

    die_with_parent(cfg.parent_pid)
    stop = stop_event()
    robot_cfg = make_config(cfg.route, cfg.behaviour, cfg.tuning, cfg.error_filter)
    world = World(WorldConfig(n_robots=cfg.n, dt_s=robot_cfg.dt_s), cfg.seed,
                  cfg.faults.late_ids())
    counters = Counters()
    mail = Mailbox(counters, cfg.n, cfg.run)
    live = Liveness(cfg.n)
    tick_now = [0]
    session = open_session(client_config(cfg.connect, cfg.zenoh_config))
    block = zenoh.CongestionControl.BLOCK
    pubs = {i: session.declare_publisher(keys.robot_in(cfg.run, i), congestion_control=block,
                                         express=EXPRESS) for i in world.ids}
    truth_pub = session.declare_publisher(keys.world_tick(cfg.run), congestion_control=block)
    status_pub = session.declare_publisher(keys.world_status(cfg.run), congestion_control=block)
    subs = [
        session.declare_subscriber(keys.all_robot_out(cfg.run), lambda s: mail.on_sample(
            str(s.key_expr), s.payload.to_bytes())),
        session.liveliness().declare_subscriber(
            keys.all_alive_robots(cfg.run), lambda s: live.on_sample(
                str(s.key_expr), s.kind == zenoh.SampleKind.PUT, tick_now[0]), history=True),
    ]
    recorder_up = threading.Event()  # --- recording (docs/recording.md) ---
    if cfg.wait_recorder:
        subs.append(session.liveliness().declare_subscriber(
            keys.alive_recorder(cfg.run), lambda s: recorder_up.set()
            if s.kind == zenoh.SampleKind.PUT else None, history=True))
    else:
        recorder_up.set()
    token = session.liveliness().declare_token(keys.alive_world(cfg.run))

    def status(event: str, **extra: Any) -> None:
        status_pub.put(json.dumps({"event": event, **extra}).encode())

    t_start = time.monotonic()
    code = 0
    log = RunLog(cfg.out, cfg.n, 0, robot_cfg.l_d_m)
    plan = cfg.faults
    runner = FaultRunner(plan, world, cfg.seed, 0)
    trace = faultmetrics.LeaderTrace(world.cfg.sensor.range_m)
    control = Control(cfg.control_fd)

    def act(k: int, ev: dict[str, Any]) -> None:
        """Carry out a process-level fault: tell the launcher; at a restart, wait for the
        fresh robots' liveliness tokens (lockstep must not step them before they listen)."""
        ups = {i: live.up_count(i) for i in ev["ids"]}
        ev["detail"]["signalled"] = control.send(ev)
        status("fault", **ev)
        print(f"world: {describe_event(ev)}", file=sys.stderr)
        if ev["kind"] != "restart" or not ev["detail"]["signalled"]:
            return
        deadline = time.monotonic() + cfg.ready_timeout_s
        while any(live.up_count(i) <= ups[i] for i in ev["ids"]) and not stop.is_set():
            if time.monotonic() > deadline:
                ev["detail"]["not_up"] = [i for i in ev["ids"] if live.up_count(i) <= ups[i]]
                print(f"world: restarted robots {ev['detail']['not_up']} not up", file=sys.stderr)
                return
            time.sleep(0.005)

    try:
        while (len(live()) < cfg.n or not recorder_up.is_set()) and not stop.is_set():
            if time.monotonic() - t_start > cfg.ready_timeout_s:
                missing = sorted(set(world.ids) - live())
                who = f"robots {missing}" if missing else "the recorder"
                print(f"world: {who} not up after {cfg.ready_timeout_s} s", file=sys.stderr)
                status("failed", reason=f"{who} not ready", missing=missing)
                return 2
            time.sleep(0.01)
        ready_s = time.monotonic() - t_start
        status("ready", ready_s=ready_s)
        t0 = time.perf_counter()
        period = None if cfg.rate_hz is None else 1.0 / cfg.rate_hz
        next_tick = time.monotonic()
        ticks_done = 0
        for k in range(cfg.steps):
            if stop.is_set():
                break
            tick_now[0] = k
            for ev in runner.begin_tick(k):
                if ev["kind"] in PROCESS_KINDS:
                    act(k, ev)
                else:
                    status("fault", **ev)
            alive = set(runner.stepped) & live()
            mail.open(k)
            for i, data in world.inbox_bytes(sorted(alive)).items():
                pubs[i].put(data)
                counters.sent += 1
            if period is None:
                mail.wait_all(k, alive, live, time.monotonic() + LOCKSTEP_DEADLINE_S)
            else:
                next_tick += period
                time.sleep(max(0.0, next_tick - time.monotonic()))
            outs = mail.take(k, realtime=period is not None, alive=alive & live())
            n_missing = len(alive - {i for i, o in outs.items() if o["tick"] == k})
            counters.missed += n_missing
            counters.late_ticks += n_missing > 0
            err = log.record(k, world.poses, outs, world.present)
            if plan:
                trace.record(world.poses, outs, runner.groups_at(k), log.last_sep)
            truth_pub.put(truth_message(  # --- recording ---
                k, world.t_s, world.poses, alive, outbox_rows(outs), world.inbox_ids,
                [counters.sent, counters.delivered, counters.late, counters.invalid,
                 counters.missed], time.perf_counter() - t0,
                [i for i in world.ids if not world.present[i]]))
            world.apply(outs)
            ticks_done = k + 1
            if k % STATUS_EVERY_TICKS == 0 or k == cfg.steps - 1:
                wall = time.perf_counter() - t0
                status("progress", step=k + 1, steps=cfg.steps, sim_time_s=world.t_s,
                       mean_error_m=None if err != err else err,
                       ticks_per_s=(k + 1) / wall if wall > 0 else 0.0)
        wall = time.perf_counter() - t0
        log.close_series(world.poses, world.present)
        summary = log.summary(
            {"mode": "distributed", "n_robots": cfg.n, "steps": ticks_done, "seed": cfg.seed,
             "dt_s": robot_cfg.dt_s, "route": cfg.route, "behaviour": cfg.behaviour,
             "tuning": cfg.tuning, "error_filter": cfg.error_filter,
             "clock": "lockstep" if period is None else
             f"realtime {cfg.rate_hz} Hz", "interrupted": ticks_done < cfg.steps},
            world.poses,
            {"steps_per_s": ticks_done / wall if wall > 0 else 0.0, "wall_s": wall,
             "ready_s": ready_s}, set(runner.stepped) if plan else None)
        if plan:
            summary.update(faultmetrics.report(runner, trace, log, world.poses, world.present,
                                               world.cfg.dt_s))
            if cfg.out is not None:
                faultmetrics.write_leaders_csv(cfg.out / "leaders.csv", trace)
        with mail.cond:  # the zenoh threads may still be counting
            summary["messages"] = asdict(counters)
            summary["messages"]["duplicate_by_robot"] = {
                str(i): c for i, c in sorted(mail.conflicts.items())}
        with live.lock:
            summary["liveliness_events"] = list(live.events)
        if cfg.out is not None:
            write_summary(cfg.out, summary)
        status("done", steps=ticks_done, interrupted=ticks_done < cfg.steps)
        code = 0 if ticks_done == cfg.steps else 130
    finally:
        control.close()
        for obj in (token, *subs, truth_pub, status_pub, *pubs.values()):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001
                pass
        session.close()
    return code


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    raise SystemExit(main())
