"""Faults: what goes wrong in a run, when, and the world's seeded decisions about deliveries.

A `FaultPlan` is a tuple of faults, parsed from command-line options (`--kill-leader-at`,
`--kill ID@STEP`, `--drop P`, `--latency D`) and/or a TOML scenario file (docs/faults.md).
`FaultRunner` applies a plan to a `World` tick by tick and returns the process-level actions
(crash, pause, resume, restart, bad actor) for the engine to carry out: the in-process engine
stops stepping a Robot object, the distributed one signals a process. Both call this same
code, so a lockstep distributed run with faults equals the in-process run with one seed.

Deliveries: a broadcast robot j sends at tick s normally reaches robot i at tick s + 1, if i
senses j then. A drop fault active at s loses it with probability p; a latency fault active
at s holds it back by `ticks` (+ a uniform 0..jitter) more ticks; a partition active at the
delivery tick loses it when i and j are in different groups. The draws for tick s come from
`np.random.Generator(SeedSequence(seed, spawn_key=(FAULT_SEED_KEY, fault index, s)))`, one
(N, N) matrix per active fault and tick, so a fate is a function of (seed, plan, s, j, i)
only, however an engine iterates. Detections are physics, not messages: faults never hide a
body from a sensor (only `remove` does).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FAULT_SEED_KEY = 3  # spawn_key prefix of the fault streams (world 0, robots 1, placement 2)
LEADER = "leader"  # ids = "leader": the robot(s) claiming leadership when the fault fires
MAX_LATENCY_TICKS = 200  # 20 s of sim time: more is no longer a delay but a loss
BAD_ACTOR_MODES = ("malformed", "spoof", "inbox", "status")
MAX_BAD_MESSAGES = 10_000
PROCESS_KINDS = ("crash", "pause", "resume", "restart", "badactor")  # engine must act


class FaultError(ValueError):
    """A fault plan that cannot run; the message is one line for the command line."""


# -- the plan --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Crash:
    """SIGKILL of robot processes; the body stays, silent and still, unless `remove`."""

    step: int
    ids: tuple[int, ...] | str
    remove: bool = False


@dataclass(frozen=True)
class Pause:
    """SIGSTOP at `step`, SIGCONT at `until` (None: stays stopped to the end)."""

    step: int
    ids: tuple[int, ...] | str
    until: int | None = None


@dataclass(frozen=True)
class Restart:
    """A crashed robot started again: a fresh process, a follower with fresh state."""

    step: int
    ids: tuple[int, ...]


@dataclass(frozen=True)
class Drop:
    """Each broadcast sent in [step, until) from a robot in src to one in dst (None: all)
    is lost with probability p."""

    step: int
    p: float
    until: int | None = None
    src: tuple[int, ...] | None = None
    dst: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Latency:
    """Broadcasts sent in [step, until) from src to dst arrive `ticks` + U{0..jitter} ticks
    later than usual (several latency faults add up)."""

    step: int
    ticks: int
    jitter: int = 0
    until: int | None = None
    src: tuple[int, ...] | None = None
    dst: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Partition:
    """From step to until (the heal; None: never), nothing is delivered between groups;
    robots listed in no group form one more group together."""

    step: int
    groups: tuple[tuple[int, ...], ...]
    until: int | None = None


@dataclass(frozen=True)
class Noise:
    """Range and bearing noise (Gaussian sigmas) from step to until (then the run's own)."""

    step: int
    range_m: float = 0.0
    bearing_rad: float = 0.0
    until: int | None = None


@dataclass(frozen=True)
class Arrive:
    """Robots added at `step`: absent before (no body, never served), then put down at a
    seeded spot 1.5..`near_m` m from a running robot, >= 1 m from every body, heading
    uniform: an operator setting new robots down beside a swarm that is already moving."""

    step: int
    ids: tuple[int, ...]
    near_m: float = 4.0


@dataclass(frozen=True)
class BadActor:
    """A process on the bus sends `count` hostile messages aimed at robot `target`."""

    step: int
    mode: str = "malformed"
    target: int = 0
    count: int = 20


Fault = Crash | Pause | Restart | Drop | Latency | Partition | Noise | Arrive | BadActor
KINDS: dict[str, type] = {"crash": Crash, "pause": Pause, "restart": Restart, "drop": Drop,
                          "latency": Latency, "partition": Partition, "noise": Noise,
                          "arrive": Arrive, "badactor": BadActor}
ARRIVE_MIN_M = 1.5  # an arriving robot is set down at least this far from its anchor robot
ARRIVE_GAP_M = 1.0  # and at least this far from every body (the start placement's gap)
ARRIVE_TRIES = 200
KIND_OF = {cls: kind for kind, cls in KINDS.items()}


def kind_of(f: Fault) -> str:
    return KIND_OF[type(f)]


@dataclass(frozen=True)
class FaultPlan:
    faults: tuple[Fault, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def __add__(self, other: FaultPlan) -> FaultPlan:
        return FaultPlan(self.faults + other.faults)

    def to_json(self) -> str:
        return json.dumps([{"kind": kind_of(f), **_jsonable(dataclasses.asdict(f))}
                           for f in self.faults])

    @staticmethod
    def from_json(text: str) -> FaultPlan:
        return FaultPlan(tuple(_build(d, f"fault {k}") for k, d in enumerate(json.loads(text))))

    def describe(self) -> list[dict[str, Any]]:
        return json.loads(self.to_json())  # type: ignore[no-any-return]

    def to_toml(self) -> str:
        """The plan as a scenario file (the format load_scenario reads)."""
        lines = []
        for f in self.describe():
            lines.append("[[fault]]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in f.items() if v is not None]
            lines.append("")
        return "\n".join(lines)

    def has(self, *kinds: str) -> bool:
        return any(kind_of(f) in kinds for f in self.faults)

    def late_ids(self) -> tuple[int, ...]:
        """Robots absent at the start (they arrive later)."""
        return tuple(sorted(i for f in self.faults if isinstance(f, Arrive) for i in f.ids))

    def check(self, n: int, steps: int) -> FaultPlan:
        """Raise FaultError (one line) unless every fault fits a run of n robots, steps."""
        for f in self.faults:
            _check_one(f, f"{kind_of(f)} at step {f.step}", n, steps)
        _check_timeline(self.faults)
        return self


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: [list(g) for g in v] if k == "groups" else (list(v) if isinstance(v, tuple)
            else v) for k, v in d.items()}


# -- parsing ---------------------------------------------------------------------------------
def _int(v: Any, name: str, where: str) -> int:
    if type(v) is not int:
        raise FaultError(f"{where}: {name} must be an integer, got {v!r}")
    return v


def _ids(v: Any, name: str, where: str, leader_ok: bool = False) -> tuple[int, ...] | str:
    if leader_ok and v == LEADER:
        return LEADER
    if type(v) is int:
        v = [v]
    if type(v) is not list or not v or any(type(x) is not int for x in v):
        extra = ' or "leader"' if leader_ok else ""
        raise FaultError(f"{where}: {name} must be a non-empty list of robot ids{extra}, "
                         f"got {v!r}")
    return tuple(v)


def _opt_ids(v: Any, name: str, where: str) -> tuple[int, ...] | None:
    return None if v is None else _ids(v, name, where)  # type: ignore[return-value]


def _float(v: Any, name: str, where: str) -> float:
    if type(v) not in (int, float) or not math.isfinite(v):
        raise FaultError(f"{where}: {name} must be a finite number, got {v!r}")
    return float(v)


def _groups(v: Any, name: str, where: str) -> tuple[tuple[int, ...], ...]:
    if type(v) is not list or not v:
        raise FaultError(f"{where}: {name} must be a list of lists of robot ids, got {v!r}")
    return tuple(_ids(g, name, where) for g in v)  # type: ignore[misc]


def _bool(v: Any, name: str, where: str) -> bool:
    if type(v) is not bool:
        raise FaultError(f"{where}: {name} must be true or false, got {v!r}")
    return v


def _mode(v: Any, name: str, where: str) -> str:
    if v not in BAD_ACTOR_MODES:
        raise FaultError(f"{where}: {name} must be one of {', '.join(BAD_ACTOR_MODES)}, "
                         f"got {v!r}")
    return str(v)


CONVERTERS = {
    "step": _int, "until": lambda v, n, w: None if v is None else _int(v, n, w),
    "ids": lambda v, n, w: _ids(v, n, w, leader_ok=True), "remove": _bool,
    "p": _float, "src": _opt_ids, "dst": _opt_ids, "ticks": _int, "jitter": _int,
    "groups": _groups, "range_m": _float, "bearing_rad": _float, "mode": _mode,
    "target": _int, "count": _int, "near_m": _float,
}


def _build(table: Any, where: str) -> Fault:
    if not isinstance(table, dict):
        raise FaultError(f"{where}: a fault is a table with a kind, got {table!r}")
    kind = table.get("kind")
    if kind not in KINDS:
        raise FaultError(f"{where}: unknown fault kind {kind!r}; kinds: {', '.join(KINDS)}")
    cls = KINDS[kind]
    where = f"{where} ({kind})"
    names = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(table) - names - {"kind"})
    if extra:
        raise FaultError(f"{where}: unknown key {extra[0]!r}; keys: {', '.join(sorted(names))}")
    args = {}
    for f in dataclasses.fields(cls):
        if f.name in table:
            args[f.name] = CONVERTERS[f.name](table[f.name], f.name, where)
        elif f.default is dataclasses.MISSING:
            raise FaultError(f"{where}: missing key {f.name!r}")
    if cls in (Restart, Arrive) and args["ids"] == LEADER:
        raise FaultError(f"{where}: {kind} needs robot ids, not \"leader\"")
    return cls(**args)  # type: ignore[no-any-return]


def load_scenario(path: Path) -> FaultPlan:
    """Faults of a TOML scenario file: `[[fault]]` tables (docs/faults.md)."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise FaultError(f"scenario {path}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise FaultError(f"scenario {path}: not TOML: {exc}") from None
    extra = sorted(set(data) - {"fault", "description"})
    if extra:
        raise FaultError(f"scenario {path}: unknown top-level key {extra[0]!r} (use [[fault]])")
    faults = data.get("fault", [])
    if not isinstance(faults, list):
        raise FaultError(f"scenario {path}: fault must be an array of tables ([[fault]])")
    return FaultPlan(tuple(_build(t, f"{path.name}: fault {k}") for k, t in enumerate(faults)))


def parse_kill(text: str) -> Crash:
    """--kill ID@STEP (ID may be 'leader')."""
    rid, sep, step = text.partition("@")
    try:
        if not sep:
            raise ValueError
        ids: tuple[int, ...] | str = LEADER if rid == LEADER else (int(rid),)
        return Crash(step=int(step), ids=ids)
    except ValueError:
        raise FaultError(f"--kill must look like ID@STEP, e.g. 3@300, got {text!r}") from None


def plan_from_options(kill_leader_at: int | None = None, kills: list[str] | None = None,
                      drop: float | None = None, latency: int | None = None,
                      jitter: int = 0, scenario: Path | None = None) -> FaultPlan:
    faults: list[Fault] = []
    if kill_leader_at is not None:
        faults.append(Crash(step=kill_leader_at, ids=LEADER))
    faults += [parse_kill(t) for t in kills or []]
    if drop is not None:
        faults.append(Drop(step=0, p=drop))
    if latency is not None:
        faults.append(Latency(step=0, ticks=latency, jitter=jitter))
    elif jitter:
        raise FaultError("--jitter needs --latency")
    plan = FaultPlan(tuple(faults))
    return plan + load_scenario(scenario) if scenario is not None else plan


# -- checks ----------------------------------------------------------------------------------
def _check_one(f: Fault, where: str, n: int, steps: int) -> None:
    def ids_ok(ids: Any, name: str) -> None:
        if ids is None or ids == LEADER:
            return
        bad = [i for i in ids if not 0 <= i < n]
        if bad:
            raise FaultError(f"{where}: robot id {bad[0]} in {name} is not in [0, {n - 1}]")
        if len(set(ids)) != len(ids):
            raise FaultError(f"{where}: {name} lists a robot twice")

    if not 0 <= f.step < steps:
        raise FaultError(f"{where}: step {f.step} is not in [0, {steps - 1}]")
    until = getattr(f, "until", None)
    if until is not None and not f.step < until <= steps:
        raise FaultError(f"{where}: until {until} is not in [{f.step + 1}, {steps}]")
    for name in ("ids", "src", "dst"):
        ids_ok(getattr(f, name, None), name)
    if isinstance(f, Drop) and not 0.0 <= f.p <= 1.0:
        raise FaultError(f"{where}: p {f.p} is not in [0, 1]")
    if isinstance(f, Latency) and not (f.ticks >= 0 and f.jitter >= 0
                                       and f.ticks + f.jitter <= MAX_LATENCY_TICKS):
        raise FaultError(f"{where}: ticks and jitter must be >= 0 with ticks + jitter <= "
                         f"{MAX_LATENCY_TICKS}")
    if isinstance(f, Partition):
        flat = [i for g in f.groups for i in g]
        ids_ok(flat, "groups")
    if isinstance(f, Noise) and (f.range_m < 0 or f.bearing_rad < 0):
        raise FaultError(f"{where}: noise sigmas must be >= 0")
    if isinstance(f, Arrive):
        if f.step < 1:
            raise FaultError(f"{where}: a robot present at step 0 does not arrive (step >= 1)")
        if 0 in f.ids:
            raise FaultError(f"{where}: robot 0 starts as the leader and cannot arrive late")
        if not ARRIVE_MIN_M <= f.near_m <= 10.0:
            raise FaultError(f"{where}: near_m {f.near_m} is not in [{ARRIVE_MIN_M}, 10]")
    if isinstance(f, BadActor):
        ids_ok((f.target,), "target")
        if not 1 <= f.count <= MAX_BAD_MESSAGES:
            raise FaultError(f"{where}: count {f.count} is not in [1, {MAX_BAD_MESSAGES}]")


def _check_timeline(faults: tuple[Fault, ...]) -> None:
    """A restart needs an earlier crash of that robot (one the plan names, or a crash of
    "leader" that may resolve to it); a robot is not crashed twice; a body that was
    removed is not restarted; a robot arrives once, and no fault names it before."""
    crashed: dict[int, Crash] = {}
    leader_crash_before: int | None = None
    arrives: dict[int, int] = {}
    for f in faults:
        for rid in f.ids if isinstance(f, Arrive) else ():
            if rid in arrives:
                raise FaultError(f"arrive at step {f.step}: robot {rid} already arrives at "
                                 f"step {arrives[rid]}")
            arrives[rid] = f.step
    for f in sorted(faults, key=lambda f: f.step):  # stable: plan order within a step
        where = f"{kind_of(f)} at step {f.step}"
        early = [j for j in _named(f) if not isinstance(f, Arrive)
                 and f.step <= arrives.get(j, -1)]
        if early:
            raise FaultError(f"{where}: robot {early[0]} arrives only at step "
                             f"{arrives[early[0]]}; name it after that")
        if isinstance(f, Crash):
            if f.ids == LEADER:
                if leader_crash_before is None:
                    leader_crash_before = f.step
                continue
            for i in f.ids:
                assert isinstance(i, int)
                if i in crashed:
                    raise FaultError(f"{where}: robot {i} is already crashed at step "
                                     f"{crashed[i].step}")
                crashed[i] = f
        elif isinstance(f, Restart):
            for i in f.ids:
                c = crashed.pop(i, None)
                if c is None and (leader_crash_before is None or leader_crash_before >= f.step):
                    raise FaultError(f"{where}: robot {i} is not crashed before step {f.step}")
                if c is not None and c.step >= f.step:
                    raise FaultError(f"{where}: robot {i} restarts at the step it crashes")
                if c is not None and c.remove:
                    raise FaultError(f"{where}: robot {i}'s body was removed at step {c.step}")


def _named(f: Fault) -> list[int]:
    """The robot ids a fault names (ids, src, dst, groups, target)."""
    out: list[int] = []
    for name in ("ids", "src", "dst"):
        v = getattr(f, name, None)
        out += list(v) if isinstance(v, tuple) else []
    out += [i for g in getattr(f, "groups", ()) for i in g]
    return out + ([f.target] if isinstance(f, BadActor) else [])


# -- deliveries ------------------------------------------------------------------------------
def _mask(ids: tuple[int, ...] | None, n: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    if ids is None:
        m[:] = True
    else:
        m[list(ids)] = True
    return m


def _active(f: Drop | Latency | Partition | Noise, k: int) -> bool:
    return f.step <= k and (f.until is None or k < f.until)


class LinkModel:
    """The fate of every broadcast: dropped, or delayed by d >= 0 extra ticks, and the
    partitions; counters of what happened to deliveries (summary.json `links`)."""

    def __init__(self, plan: FaultPlan, n: int, seed: int) -> None:
        self.n, self.seed = n, seed
        self.drops = [(k, f) for k, f in enumerate(plan.faults) if isinstance(f, Drop)]
        self.lats = [(k, f) for k, f in enumerate(plan.faults) if isinstance(f, Latency)]
        self.parts = [f for f in plan.faults if isinstance(f, Partition)]
        self.max_delay = sum(f.ticks + f.jitter for _, f in self.lats)
        self._fates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.counters = {"delivered": 0, "delayed": 0, "dropped": 0, "partitioned": 0,
                         "superseded": 0}

    def _rng(self, index: int, s: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(
            self.seed, spawn_key=(FAULT_SEED_KEY, index, s)))

    def fates(self, s: int) -> tuple[np.ndarray, np.ndarray]:
        """(dropped, delay): (N, N) arrays indexed [sender j, receiver i] for tick s."""
        got = self._fates.get(s)
        if got is not None:
            return got
        n = self.n
        dropped = np.zeros((n, n), dtype=bool)
        delay = np.zeros((n, n), dtype=np.int64)
        for k, fd in self.drops:
            if _active(fd, s):
                u = self._rng(k, s).random((n, n))
                dropped |= (u < fd.p) & _mask(fd.src, n)[:, None] & _mask(fd.dst, n)[None, :]
        for k, fl in self.lats:
            if _active(fl, s):
                d = np.full((n, n), fl.ticks, dtype=np.int64)
                if fl.jitter:
                    d += self._rng(k, s).integers(0, fl.jitter + 1, (n, n))
                delay += np.where(_mask(fl.src, n)[:, None] & _mask(fl.dst, n)[None, :], d, 0)
        self._fates[s] = (dropped, delay)
        for old in [t for t in self._fates if t < s - self.max_delay - 1]:
            del self._fates[old]
        return dropped, delay

    def groups_at(self, k: int) -> np.ndarray | None:
        """Group label per robot under the partitions active at tick k (None: none)."""
        active = [f for f in self.parts if _active(f, k)]
        if not active:
            return None
        label = np.zeros(self.n, dtype=np.int64)
        for p in active:  # overlapping partitions: robots must share a group in each
            g = np.full(self.n, len(p.groups), dtype=np.int64)
            for gi, ids in enumerate(p.groups):
                g[list(ids)] = gi
            label = label * (len(p.groups) + 1) + g
        return label

    def pick(self, k: int, j: int, i: int, sent: dict[int, dict[int, Any]],
             groups: np.ndarray | None) -> int | None:
        """The send tick of j's broadcast that reaches i at tick k (the newest of those
        arriving now), or None. Counts what happened."""
        if groups is not None and groups[j] != groups[i]:
            self.counters["partitioned"] += j in sent.get(k - 1, ())
            return None
        best = None
        for s in range(k - 1, k - 2 - self.max_delay, -1):
            if s < 0:
                break
            if j not in sent.get(s, ()):
                continue
            dropped, delay = self.fates(s)
            if s + 1 + int(delay[j, i]) != k:
                continue
            if dropped[j, i]:
                self.counters["dropped"] += 1
            elif best is None:
                best = s
            else:
                self.counters["superseded"] += 1
        if best is not None:
            self.counters["delivered"] += 1
            self.counters["delayed"] += best != k - 1
        return best


def delivery_fate(plan: FaultPlan, n: int, seed: int, s: int, j: int, i: int) -> int | None:
    """Extra delay in ticks of the broadcast j sends to i at tick s; None if it is dropped
    (partitions aside: they depend on the delivery tick)."""
    dropped, delay = LinkModel(plan, n, seed).fates(s)
    return None if dropped[j, i] else int(delay[j, i])


# -- applying a plan -------------------------------------------------------------------------
@dataclass
class _Action:
    step: int
    order: int
    kind: str  # an event kind
    index: int  # fault index in the plan
    fault: Fault


def _actions(plan: FaultPlan) -> list[_Action]:
    ends = {"pause": "resume", "drop": "drop_end", "latency": "latency_end",
            "partition": "heal", "noise": "noise_end"}
    out = []
    for k, f in enumerate(plan.faults):
        kind = kind_of(f)
        out.append(_Action(f.step, 1, kind, k, f))
        until = getattr(f, "until", None)
        if until is not None and kind in ends:
            out.append(_Action(until, 0, ends[kind], k, f))  # ends first within a step
    return sorted(out, key=lambda a: (a.step, a.order, a.index))


class FaultRunner:
    """Applies a plan to a World, tick by tick: `begin_tick(k)` before tick k's inboxes.

    It keeps which robots run (`stepped`: they get an inbox this tick), which are paused or
    crashed, installs the LinkModel and noise in the world, and logs every fault applied as
    an event {step, t_s, kind, ids, detail, fault} (summary.json `events`)."""

    def __init__(self, plan: FaultPlan, world: Any, seed: int, leader_id: int = 0) -> None:
        self.plan = plan
        self.world = world
        self.seed = seed
        self.leader_id = leader_id
        self.state = dict.fromkeys(world.ids, "running")  # running | paused | crashed | absent
        for i in plan.late_ids():
            self.state[i] = "absent"
            world.present[i] = False
        self.removed: set[int] = set()
        self.base_sensor = world.cfg.sensor
        self.events: list[dict[str, Any]] = []
        self.todo = _actions(plan)
        self._paused: dict[int, list[int]] = {}  # pause fault index -> the robots it stopped
        self.links = None
        if plan.has("drop", "latency", "partition"):
            self.links = LinkModel(plan, len(world.ids), seed)
            world.links = self.links

    @property
    def stepped(self) -> list[int]:
        return [i for i, s in self.state.items() if s == "running"]

    def groups_at(self, k: int) -> np.ndarray | None:
        return None if self.links is None else self.links.groups_at(k)

    def begin_tick(self, k: int) -> list[dict[str, Any]]:
        """Apply the faults due at tick k; return their events (process actions included)."""
        evs = []
        while self.todo and self.todo[0].step <= k:
            a = self.todo.pop(0)
            evs.append(self._apply(a, k))
        self.events += evs
        return evs

    def _resolve(self, ids: tuple[int, ...] | str) -> list[int]:
        if not isinstance(ids, str):
            return list(ids)
        bcs = self.world.broadcasts
        claim = sorted(j for j, bc in bcs.items() if bc["role"] == "leader")
        if not bcs and self.world.tick == 0:
            claim = [self.leader_id]
        return claim

    def _apply(self, a: _Action, k: int) -> dict[str, Any]:
        f, kind = a.fault, a.kind
        ids: list[int] = []
        detail: dict[str, Any] = {}
        if isinstance(f, Crash):
            want = self._resolve(f.ids)
            ids = [i for i in want if self.state[i] not in ("crashed", "absent")]
            for i in ids:
                self.state[i] = "crashed"
            if f.remove:
                for i in ids:
                    self.world.present[i] = False
                    self.removed.add(i)
            detail = {"remove": f.remove, "leader": f.ids == LEADER}
            if len(ids) < len(want) or not want:
                detail["skipped"] = ("no robot claims to lead" if not want
                                     else "already crashed or not arrived")
        elif isinstance(f, Pause) and kind == "pause":
            ids = [i for i in self._resolve(f.ids) if self.state[i] == "running"]
            for i in ids:
                self.state[i] = "paused"
            detail = {"until": f.until, "leader": f.ids == LEADER}
            self._paused[a.index] = ids
        elif isinstance(f, Pause):  # resume the robots this pause stopped, if not crashed
            ids = [i for i in self._paused.get(a.index, []) if self.state[i] == "paused"]
            for i in ids:
                self.state[i] = "running"
        elif isinstance(f, Restart):
            ids = [i for i in f.ids if self.state[i] == "crashed" and i not in self.removed]
            for i in ids:
                self.state[i] = "running"
            if len(ids) < len(f.ids):
                detail["skipped"] = [i for i in f.ids if i not in ids]
        elif isinstance(f, Drop):
            ids = [] if f.src is None else list(f.src)
            detail = {"p": f.p, "until": f.until, "src": f.src, "dst": f.dst}
        elif isinstance(f, Latency):
            ids = [] if f.src is None else list(f.src)
            detail = {"ticks": f.ticks, "jitter": f.jitter, "until": f.until, "src": f.src,
                      "dst": f.dst}
        elif isinstance(f, Partition):
            detail = {"groups": [list(g) for g in f.groups], "until": f.until}
        elif isinstance(f, Noise):
            sensor = self.base_sensor if kind == "noise_end" else dataclasses.replace(
                self.base_sensor, range_noise_m=f.range_m, bearing_noise_rad=f.bearing_rad)
            self.world.cfg = dataclasses.replace(self.world.cfg, sensor=sensor)
            detail = {"range_m": sensor.range_noise_m, "bearing_rad": sensor.bearing_noise_rad}
        elif isinstance(f, Arrive):
            detail = self._arrive(f, a.index, k)
            ids = [int(i) for i in detail["poses"]]
        elif isinstance(f, BadActor):
            ids = [f.target]
            detail = {"mode": f.mode, "count": f.count}
        return {"step": k, "t_s": round(k * self.world.cfg.dt_s, 6), "kind": kind,
                "ids": ids, "detail": detail, "fault": a.index}


    def _arrive(self, f: Arrive, index: int, k: int) -> dict[str, Any]:
        """Set f's robots down beside the swarm (seeded by (seed, fault index, k)): each
        next to a running robot drawn at random, 1.5..near_m m from it and >= 1 m from
        every body; then they are served from this tick on."""
        rng = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(FAULT_SEED_KEY, index, k)))
        w = self.world
        poses: dict[str, list[float]] = {}
        anchors: dict[str, int] = {}
        for i in f.ids:
            if self.state[i] != "absent":
                continue  # cannot happen with a checked plan (no fault names it before)
            running = [j for j, s in self.state.items() if s == "running" and w.present[j]]
            spot = None
            for _ in range(ARRIVE_TRIES if running else 0):
                j = running[int(rng.integers(len(running)))]
                r = rng.uniform(ARRIVE_MIN_M, f.near_m)
                a = rng.uniform(-math.pi, math.pi)
                p = w.poses[j, :2] + r * np.array([math.cos(a), math.sin(a)])
                others = w.poses[w.present, :2]
                if np.all(np.hypot(*(others - p).T) >= ARRIVE_GAP_M):
                    spot = (p, j)
                    break
            if spot is None:  # nobody to stand beside, or no room: it stays out
                continue
            p, j = spot
            w.poses[i] = (p[0], p[1], rng.uniform(-math.pi, math.pi))
            w.present[i] = True
            self.state[i] = "running"
            poses[str(i)] = [round(float(v), 6) for v in w.poses[i]]
            anchors[str(i)] = j
        detail: dict[str, Any] = {"poses": poses, "beside": anchors}
        missing = [i for i in f.ids if str(i) not in poses]
        if missing:
            detail["skipped"] = missing
        return detail


def describe_event(ev: dict[str, Any]) -> str:
    """One line for logs and recordings."""
    ids = f" robots {ev['ids']}" if ev["ids"] else ""
    det = ", ".join(f"{k} {v}" for k, v in ev["detail"].items() if v not in (None, False))
    return f"fault {ev['kind']}{ids} at step {ev['step']}" + (f" ({det})" if det else "")
