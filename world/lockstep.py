"""The one tick loop of a run, and the lockstep rules of the distributed exchange.

Theory of operation. A run is `steps` ticks of 0.1 s. At tick k the loop (1) applies the
faults due at k (world/faults.py), handing the process-level ones (crash, pause, restart, a
bad actor) to the engine; (2) builds the inbox of every robot that runs and exists (its
detections and the broadcasts it hears); (3) exchanges them for the robots' outboxes through
the engine's `Exchange`; (4) scores ground truth (RunLog, the leader trace) and hands the tick
to the recording sink; (5) integrates the commands (eq. 1). The in-process engine
(launcher/engine.py) steps Robot objects inside `exchange`; the world process (world/node.py)
publishes the inboxes on the bus and waits for the replies. Everything else is this code, so
both engines give the same trajectories bit for bit in lockstep.

On the bus the rules are the `Mailbox`'s: an outbox counts only on its own robot's key, for a
tick whose inboxes went out (never ahead of the open tick, never more than TICK_WINDOW
ahead of the last integrated one), the first one per robot and tick (a second is a
duplicate); one that arrives after its tick was integrated is late. Lockstep waits until
every robot that got an inbox and still holds its liveliness token answered, or a deadline;
real time waits for the wall clock and lets a live robot without a fresh outbox keep its
latest command for up to TICK_WINDOW ticks. A (robot, tick) integrated without that robot's
outbox is missed; a tick with any missed robot is a late tick.

No zenoh here: the Mailbox is fed by whatever thread receives samples, and its clock is
passed in, so these rules are unit-tested without a process (tests/test_lockstep.py).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

from model.geometry import L_D_M
from model.kinematics import DT_S
from model.spec import RunSpec
from wire import keys
from wire.messages import WireError, decode_outbox
from world import faultmetrics
from world.faults import FaultRunner
from world.runlog import RunLog, write_summary
from world.world import World, WorldConfig

LEADER_ID = 0  # robot 0 starts as the leader
TICK_WINDOW = 10  # an outbox for a tick beyond the current one + this is refused

Outbox = dict[str, Any]
Clock = Callable[[], float]


class Exchange(Protocol):
    """What an engine does for the loop."""

    def live(self) -> set[int]:
        """The robots whose process (or object) exists now."""
        ...

    def on_fault(self, tick: int, event: dict[str, Any]) -> None:
        """Carry out or log a fault event the plan fired at `tick`."""
        ...

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Outbox]:
        """Deliver tick `tick`'s encoded inboxes; return the outboxes to integrate."""
        ...


class TickSink(Protocol):
    """Where a tick's ground truth goes for the recording (a Recorder, or the bus)."""

    def tick(self, loop: TickLoop, k: int, alive: list[int], outs: dict[int, Outbox]) -> None:
        ...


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

    def tally(self, tick: int, alive: set[int], outs: dict[int, Outbox]) -> int:
        """Count the robots of `alive` integrated at `tick` without their own outbox."""
        missing = len(alive - {i for i, o in outs.items() if o["tick"] == tick})
        self.missed += missing
        self.late_ticks += missing > 0
        return missing


class Mailbox:
    """Thread-safe store of the outboxes a receiving thread hands in (see the module's
    rules). Refused (counted invalid): undecodable, an id outside 0..n-1 or not the one in
    its key, ticks ahead of the open tick or more than TICK_WINDOW ahead."""

    def __init__(self, counters: Counters, n: int, run: str,
                 clock: Clock = time.monotonic, user: bool = False) -> None:
        """`user`: outboxes carry a user controller's broadcast envelope (wire.schema)."""
        self.n, self.run, self.clock, self.user = n, run, clock, user
        self.cond = threading.Condition()
        self.by_tick: dict[int, dict[int, Outbox]] = {}
        self.latest: dict[int, Outbox] = {}
        self.integrated = -1  # last tick integrated
        self.opened = -1  # last tick whose inboxes went out: no honest outbox is ahead of it
        self.c = counters
        self.conflicts: dict[int, int] = {}  # robot id -> duplicate outboxes on its key
        self.last_in: dict[int, float] = {}  # tick -> clock when its latest outbox was filed

    def on_sample(self, key: str, data: bytes) -> str | None:
        """File one received sample. Returns a line to log for the first refusal of each
        kind (the counts of all of them are in summary.json), else None."""
        rid = keys.robot_id_of(key, self.run)
        try:
            if rid is None or rid >= self.n:
                raise WireError(f"no robot of this run publishes on {key}")
            out = decode_outbox(data, expect_id=rid, user=self.user)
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
            return f"dropped a message on {key}: {exc}" if first else None
        self._file(out)
        return None

    def _file(self, out: Outbox) -> None:
        with self.cond:
            if out["tick"] <= self.integrated:
                self.c.late += 1
            elif out["id"] in self.by_tick.setdefault(out["tick"], {}):
                self.c.duplicate += 1
                self.conflicts[out["id"]] = self.conflicts.get(out["id"], 0) + 1
                return
            else:
                self.by_tick[out["tick"]][out["id"]] = out
                self.last_in[out["tick"]] = self.clock()
            prev = self.latest.get(out["id"])
            if prev is None or prev["tick"] < out["tick"]:
                self.latest[out["id"]] = out
            self.cond.notify_all()

    def wait_all(self, tick: int, want: set[int], live: Callable[[], set[int]],
                 deadline: float) -> bool:
        """Block until every robot in want & live() answered `tick` (True), or until the
        deadline on this mailbox's clock (False)."""
        with self.cond:
            while True:
                got = self.by_tick.get(tick, {})
                if all(i in got for i in want & live()):
                    return True
                left = deadline - self.clock()
                if left <= 0:
                    return False
                self.cond.wait(timeout=min(left, 0.05))

    def open(self, tick: int) -> None:
        with self.cond:
            self.opened = tick

    def take(self, tick: int, realtime: bool, alive: set[int]) -> dict[int, Outbox]:
        """The outboxes integrated at `tick` from the robots in `alive`: exact-tick ones; in
        real time a live robot without one keeps its latest earlier command for up to
        TICK_WINDOW ticks; a robot that is gone stands still and says nothing."""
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

    def last_answer(self, tick: int) -> float | None:
        """When the last outbox of `tick` filed before its integration came in (None: none
        did); forgets the tick."""
        with self.cond:
            return self.last_in.pop(tick, None)


class Liveness:
    """Which robot processes hold their liveliness token (fed by the token subscriber)."""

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


W = TypeVar("W", bound=World)


def new_world(spec: RunSpec, cls: type[W] = World) -> W:  # type: ignore[assignment]
    """The run's World at tick 0 (one world, or a shard's replica: world/sharding.py)."""
    return cls(WorldConfig(n_robots=spec.n, dt_s=DT_S), spec.seed, spec.faults.late_ids())


class TickLoop:
    """One run's world, fault runner and scoring, stepped one tick at a time by an engine.

    `step(k, exchange, sink)` is the whole lockstep logic; `summary(...)` the run's
    summary.json, whatever the engine and however the run ended."""

    def __init__(self, spec: RunSpec, out: Path | None, mode: str) -> None:
        self.spec, self.out, self.mode = spec, out, mode
        self.plan = spec.faults
        self.world: World = new_world(spec)
        self.runner = FaultRunner(self.plan, self.world, spec.seed, LEADER_ID)
        self.trace = faultmetrics.LeaderTrace(self.world.cfg.sensor.range_m)
        self.log = RunLog(out, spec.n, LEADER_ID, L_D_M, spec.control.behaviour)
        self.done = 0  # ticks integrated
        self.last_error = math.nan

    def step(self, k: int, ex: Exchange, sink: TickSink | None = None) -> float:
        """Tick k: faults, inboxes, exchange, scoring, recording, integration. Returns the
        swarm-mean true error (NaN while a follower tracks nobody)."""
        alive, inboxes = self.begin(k, ex)
        return self.finish(k, alive, ex.exchange(k, inboxes), sink)

    def begin(self, k: int, ex: Exchange) -> tuple[list[int], dict[int, bytes]]:
        """The first half of `step`: tick k's faults, then the inboxes of the robots that
        run (for a driver that gets the outboxes elsewhere: the PettingZoo environment)."""
        for ev in self.runner.begin_tick(k):
            ex.on_fault(k, ev)
        alive = sorted(set(self.runner.stepped) & ex.live())
        # world shards (world/node.py ShardExchange) build the inboxes themselves
        remote = getattr(ex, "remote_inboxes", False)
        return alive, dict.fromkeys(alive, b"") if remote else self.world.inbox_bytes(alive)

    def finish(self, k: int, alive: list[int], outs: dict[int, Outbox],
               sink: TickSink | None = None) -> float:
        """The second half of `step`: score tick k, record it, integrate the outboxes."""
        w = self.world
        err = self._score(k, w.poses, w.present, outs)
        if sink is not None:
            sink.tick(self, k, alive, outs)
        w.apply(outs)
        self.done, self.last_error = k + 1, err
        return err

    def step_deferred(self, k: int, ex: Exchange) -> Scoring:
        """`step` without the scoring: faults, inboxes, exchange, integration; the scoring of
        tick k (RunLog, leader trace; the sink is the caller's) comes back as a `Scoring` of
        a snapshot of the tick, to run later. The world process runs it once it published
        tick k + 1's inboxes, while the robots compute, instead of between the tick's
        deadline and the next inboxes. Same numbers as `step`: the same inputs, scored in
        the same order."""
        alive, outs = self._exchange(k, ex)
        w = self.world
        snap = Scoring(self, k, w.t_s, w.poses, w.present.copy(), w.inbox_ids, alive, outs)
        w.apply(outs)  # a new poses array: the snapshot's stays tick k's
        self.done = k + 1
        return snap

    def _exchange(self, k: int, ex: Exchange) -> tuple[list[int], dict[int, Outbox]]:
        alive, inboxes = self.begin(k, ex)
        return alive, ex.exchange(k, inboxes)

    def _score(self, k: int, poses: Any, present: Any, outs: dict[int, Outbox]) -> float:
        err = self.log.record(k, poses, outs, present)
        if self.plan:
            self.trace.record(poses, outs, self.runner.groups_at(k), self.log.last_sep)
        return err

    def summary(self, timing: dict[str, float], extra: dict[str, Any] | None = None,
                ) -> dict[str, Any]:
        """Close the CSVs and write (if the run has an out dir) and return summary.json."""
        w, spec = self.world, self.spec
        self.log.close_series(w.poses, w.present)
        head = {"mode": self.mode, **spec.describe(), "steps": self.done,
                "clock": spec.clock.name, "interrupted": self.done < spec.steps}
        summary = self.log.summary(head, w.poses, timing,
                                   set(self.runner.stepped) if self.plan else None)
        if self.plan:
            summary.update(faultmetrics.report(self.runner, self.trace, self.log, w.poses,
                                               w.present, w.cfg.dt_s))
            if self.out is not None:
                faultmetrics.write_leaders_csv(self.out / "leaders.csv", self.trace)
        summary.update(extra or {})
        if self.out is not None:
            write_summary(self.out, summary)
        return summary


@dataclass
class Scoring:
    """Tick k as it was integrated (poses before the move, bodies present, who heard whom,
    the outboxes), for `TickLoop.step_deferred`'s scoring after the world moved on."""

    loop: TickLoop
    k: int
    t_s: float
    poses: Any
    present: Any
    inbox_ids: list[list[int]]
    alive: list[int]
    outs: dict[int, Outbox]

    def __call__(self) -> float:
        """Score the tick (each Scoring once, in tick order); the swarm-mean true error."""
        err = self.loop._score(self.k, self.poses, self.present, self.outs)
        self.loop.last_error = err
        return err


def message_counts(c: Counters, mail: Mailbox) -> dict[str, Any]:
    """summary.json `messages` of a bus run."""
    with mail.cond:  # the receiving threads may still be counting
        d = asdict(c)
        d["duplicate_by_robot"] = {str(i): n for i, n in sorted(mail.conflicts.items())}
    return d
