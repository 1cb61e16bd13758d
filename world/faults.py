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
delivery tick loses it when i and j are in different groups. The draws of a fault at tick s
come from `Generator(SeedSequence(seed, spawn_key=(FAULT_SEED_KEY, *key, s)))` (`fault_rng`),
one (N, N) matrix per active fault and tick, where `key` is the fault's own identity, not its
place in the plan (`FaultPlan.stream_keys`): four 32-bit words of the sha256 of its
canonical JSON (kind and fields) and an occurrence number among identical faults. So a fate
is a function of (seed, the fault, s, j, i) only, however an engine iterates, and adding a
fault to a plan (say `--kill leader@S`, which goes before `--drop`) changes nothing before
S. An arrival draws its spots from its own stream the same way. Detections are physics,
not messages: message faults never hide a body from a sensor (only `remove` does).

A robot's own sensor and wheels (`BodyFaults`): a bias shifts the detections of the robots it
names, a dropout loses single detections (an (N, N) matrix per active fault and tick from
the fault's stream, [observer i, sensed j]) but not the sensed robot's broadcast, which
still arrives; an actuation fault perturbs the applied (v, w) of the running robots it
names with an (N, 4) standard-normal matrix per active fault and tick, then clips to the
speed limits. Both engines integrate in the one World, so they agree bit for bit.

A robot's fault state is a small state machine (`RobotState`, `next_state`): it starts
RUNNING, or ABSENT if it arrives later; CRASH takes a running or paused robot to CRASHED,
PAUSE a running one to PAUSED, RESUME a paused one back, RESTART a crashed one (its body not
removed) back to RUNNING, ARRIVE an absent one to RUNNING. Any other event raises and
changes nothing; the runner skips (and logs as skipped) the robots a fault cannot apply to.
The runner changes the world only through the `FaultWorld` methods (set_present,
set_sensor_noise, install_links, install_body_faults, place), never by writing its
attributes.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from model.faultplan import (  # noqa: F401  (the plan's names, re-exported for the engines)
    ARRIVE_GAP_M,
    ARRIVE_MIN_M,
    ARRIVE_TRIES,
    BAD_ACTOR_MODES,
    BODY_KINDS,
    CONVERTERS,
    FAULT_SEED_KEY,
    KIND_OF,
    KINDS,
    LEADER,
    MAX_BAD_MESSAGES,
    MAX_LATENCY_TICKS,
    PROCESS_KINDS,
    Actuation,
    Arrive,
    BadActor,
    Bias,
    Crash,
    Drop,
    Dropout,
    Fault,
    FaultError,
    FaultPlan,
    Latency,
    Noise,
    Partition,
    Pause,
    Restart,
    _bool,
    _build,
    _check_one,
    _check_timeline,
    _float,
    _groups,
    _ids,
    _int,
    _jsonable,
    _mode,
    _named,
    _opt_ids,
    kind_of,
    load_scenario,
    parse_kill,
    plan_from_options,
)
from model.kinematics import Limits, saturate, wrap_scalar
from world.sensing import Detection, SensorConfig


def fault_rng(seed: int, key: tuple[int, ...], s: int) -> np.random.Generator:
    """The draws of the fault with stream key `key` (FaultPlan.stream_keys) at tick s."""
    return np.random.default_rng(np.random.SeedSequence(
        seed, spawn_key=(FAULT_SEED_KEY, *key, s)))


# -- deliveries ------------------------------------------------------------------------------
def _mask(ids: tuple[int, ...] | None, n: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    if ids is None:
        m[:] = True
    else:
        m[list(ids)] = True
    return m


def _active(f: Drop | Latency | Partition | Noise | Bias | Dropout | Actuation, k: int,
            ) -> bool:
    return f.step <= k and (f.until is None or k < f.until)


class LinkModel:
    """The fate of every broadcast: dropped, or delayed by d >= 0 extra ticks, and the
    partitions; counters of what happened to deliveries (summary.json `links`)."""

    def __init__(self, plan: FaultPlan, n: int, seed: int) -> None:
        self.n, self.seed = n, seed
        keyed = list(zip(plan.stream_keys(), plan.faults, strict=True))
        self.drops = [(key, f) for key, f in keyed if isinstance(f, Drop)]
        self.lats = [(key, f) for key, f in keyed if isinstance(f, Latency)]
        self.parts = [f for f in plan.faults if isinstance(f, Partition)]
        self.max_delay = sum(f.ticks + f.jitter for _, f in self.lats)
        self._fates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.counters = {"delivered": 0, "delayed": 0, "dropped": 0, "partitioned": 0,
                         "superseded": 0}

    def _rng(self, key: tuple[int, ...], s: int) -> np.random.Generator:
        return fault_rng(self.seed, key, s)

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


# -- a robot's own sensor and wheels ---------------------------------------------------------
class BodyFaults:
    """Bias and dropout of detections, slip of the wheels (the module's text); counters of
    what they did (summary.json `body_faults`)."""

    def __init__(self, plan: FaultPlan, n: int, seed: int) -> None:
        self.n, self.seed = n, seed
        keyed = list(zip(plan.stream_keys(), plan.faults, strict=True))
        self.biases = [f for f in plan.faults if isinstance(f, Bias)]
        self.dropouts = [(key, f) for key, f in keyed if isinstance(f, Dropout)]
        self.slips = [(key, f) for key, f in keyed if isinstance(f, Actuation)]
        self.counters = {"detections_lost": 0, "detections_biased": 0, "commands_slipped": 0}

    def sense(self, k: int, dets: list[list[Detection]], to: list[int],
              ) -> list[list[Detection]]:
        """Tick k's detections of the robots in `to` as their sensors report them (rows of
        the others unchanged); the input is not modified."""
        bias = [f for f in self.biases if _active(f, k)]
        drops = [(key, f) for key, f in self.dropouts if _active(f, k)]
        if not bias and not drops:
            return dets
        n = self.n
        lost = np.zeros((n, n), dtype=bool)
        for key, fd in drops:
            lost |= (fault_rng(self.seed, key, k).random((n, n)) < fd.p) \
                & _mask(fd.ids, n)[:, None]
        shift = np.zeros((n, 2))
        for fb in bias:
            m = _mask(fb.ids, n)
            shift[m, 0] += fb.range_m
            shift[m, 1] += fb.bearing_rad
        out = list(dets)
        c = self.counters
        for i in to:
            dr, db = float(shift[i, 0]), float(shift[i, 1])
            row = []
            for j, r, b in dets[i]:
                if lost[i, j]:
                    c["detections_lost"] += 1
                    continue
                if dr or db:
                    r, b = max(r + dr, 0.0), wrap_scalar(b + db)
                    c["detections_biased"] += 1
                row.append((j, r, b))
            out[i] = row
        return out

    def actuate(self, k: int, cmd: np.ndarray, running: list[int], limits: Limits,
                ) -> np.ndarray:
        """The (N, 2) speeds applied at tick k for the commands `cmd` (robots not in
        `running` keep theirs: a still body does not slip)."""
        active = [(key, f) for key, f in self.slips if _active(f, k)]
        if not active:
            return cmd
        n = self.n
        u = saturate(cmd, limits)
        run = _mask(tuple(running), n) if running else np.zeros(n, dtype=bool)
        for key, fa in active:
            z = fault_rng(self.seed, key, k).standard_normal((n, 4))
            m = run & _mask(fa.ids, n)
            u[m, 0] = u[m, 0] * (1.0 + fa.v_rel * z[m, 0]) + fa.v_abs_mps * z[m, 1]
            u[m, 1] = u[m, 1] * (1.0 + fa.w_rel * z[m, 2]) + fa.w_abs_rps * z[m, 3]
            self.counters["commands_slipped"] += int(m.sum())
        return saturate(u, limits)


# -- a robot's fault state -------------------------------------------------------------------
class RobotState(enum.StrEnum):
    """Whether a robot is served this tick (RUNNING) and, if not, why; the value is the name
    summary.json `robot_states` and `bodies` record."""

    RUNNING = "running"
    PAUSED = "paused"  # stopped (SIGSTOP), to be resumed
    CRASHED = "crashed"  # killed; its body stays unless removed; a restart brings it back
    ABSENT = "absent"  # not arrived yet (or its arrival found no room): no body


class StateEvent(enum.Enum):
    CRASH = "crash"
    PAUSE = "pause"
    RESUME = "resume"
    RESTART = "restart"
    ARRIVE = "arrive"


STATE_TRANSITIONS: dict[tuple[RobotState, StateEvent], RobotState] = {
    (RobotState.RUNNING, StateEvent.CRASH): RobotState.CRASHED,
    (RobotState.PAUSED, StateEvent.CRASH): RobotState.CRASHED,
    (RobotState.RUNNING, StateEvent.PAUSE): RobotState.PAUSED,
    (RobotState.PAUSED, StateEvent.RESUME): RobotState.RUNNING,
    (RobotState.CRASHED, StateEvent.RESTART): RobotState.RUNNING,
    (RobotState.ABSENT, StateEvent.ARRIVE): RobotState.RUNNING,
}


class IllegalStateTransitionError(ValueError):
    """A fault event that cannot apply to a robot in its state (the runner checks first)."""


def can_apply(state: RobotState, event: StateEvent) -> bool:
    return (state, event) in STATE_TRANSITIONS


def next_state(state: RobotState, event: StateEvent) -> RobotState:
    """The state after `event`; raises IllegalStateTransitionError if the table forbids it."""
    try:
        return STATE_TRANSITIONS[(state, event)]
    except KeyError:
        raise IllegalStateTransitionError(
            f"{event.value} cannot apply to a robot that is {state.value}") from None


class _WorldConfigView(Protocol):
    @property
    def dt_s(self) -> float: ...
    @property
    def sensor(self) -> SensorConfig: ...


class FaultWorld(Protocol):
    """What the runner needs of a world (world.world.World): reads, and four writes."""

    @property
    def ids(self) -> list[int]: ...
    @property
    def cfg(self) -> _WorldConfigView: ...
    @property
    def tick(self) -> int: ...
    @property
    def poses(self) -> np.ndarray: ...
    @property
    def present(self) -> np.ndarray: ...
    @property
    def broadcasts(self) -> dict[int, dict[str, Any]]: ...

    def set_present(self, i: int, present: bool) -> None: ...
    def set_sensor_noise(self, range_m: float, bearing_rad: float) -> None: ...
    def install_links(self, links: LinkModel) -> None: ...
    def install_body_faults(self, body: BodyFaults) -> None: ...
    def place(self, i: int, x: float, y: float, theta: float) -> None: ...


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
            "partition": "heal", "noise": "noise_end", "bias": "bias_end",
            "dropout": "dropout_end", "actuation": "actuation_end"}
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

    def __init__(self, plan: FaultPlan, world: FaultWorld, seed: int,
                 leader_id: int = 0) -> None:
        self.plan = plan
        self.world = world
        self.seed = seed
        self.leader_id = leader_id
        self.state = dict.fromkeys(world.ids, RobotState.RUNNING)
        for i in plan.late_ids():
            self.state[i] = RobotState.ABSENT
            world.set_present(i, False)
        self.removed: set[int] = set()  # crashed with the body taken out: never restarted
        self.base_sensor = world.cfg.sensor
        self.events: list[dict[str, Any]] = []
        self.todo = _actions(plan)
        self.keys = plan.stream_keys()  # per fault, the key of its random streams
        self._paused: dict[int, list[int]] = {}  # pause fault index -> the robots it stopped
        self.links: LinkModel | None = None
        if plan.has("drop", "latency", "partition"):
            self.links = LinkModel(plan, len(world.ids), seed)
            world.install_links(self.links)
        self.body: BodyFaults | None = None
        if plan.has(*BODY_KINDS):
            self.body = BodyFaults(plan, len(world.ids), seed)
            world.install_body_faults(self.body)

    @property
    def stepped(self) -> list[int]:
        return [i for i, s in self.state.items() if s is RobotState.RUNNING]

    def _move(self, ids: list[int], event: StateEvent) -> list[int]:
        """Feed `event` to each robot it can apply to; return those (the rest are skipped)."""
        moved = [i for i in ids if can_apply(self.state[i], event)]
        for i in moved:
            self.state[i] = next_state(self.state[i], event)
        return moved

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
            ids = self._move(want, StateEvent.CRASH)
            if f.remove:
                for i in ids:
                    self.world.set_present(i, False)
                    self.removed.add(i)
            detail = {"remove": f.remove, "leader": f.ids == LEADER}
            if len(ids) < len(want) or not want:
                detail["skipped"] = ("no robot claims to lead" if not want
                                     else "already crashed or not arrived")
        elif isinstance(f, Pause) and kind == "pause":
            ids = self._move(self._resolve(f.ids), StateEvent.PAUSE)
            detail = {"until": f.until, "leader": f.ids == LEADER}
            self._paused[a.index] = ids
        elif isinstance(f, Pause):  # resume the robots this pause stopped, if not crashed
            ids = self._move(self._paused.get(a.index, []), StateEvent.RESUME)
        elif isinstance(f, Restart):
            ids = self._move([i for i in f.ids if i not in self.removed], StateEvent.RESTART)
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
            base = self.base_sensor
            r, b = ((base.range_noise_m, base.bearing_noise_rad) if kind == "noise_end"
                    else (f.range_m, f.bearing_rad))
            self.world.set_sensor_noise(r, b)
            detail = {"range_m": r, "bearing_rad": b}
        elif isinstance(f, (Bias, Dropout, Actuation)):
            ids = [] if f.ids is None else list(f.ids)
            detail = {k: v for k, v in dataclasses.asdict(f).items()
                      if k not in ("step", "ids") and v not in (0.0, None)}
            if kind.endswith("_end"):
                detail = {}
        elif isinstance(f, Arrive):
            detail = self._arrive(f, self.keys[a.index], k)
            ids = [int(i) for i in detail["poses"]]
        elif isinstance(f, BadActor):
            ids = [f.target]
            detail = {"mode": f.mode, "count": f.count}
        return {"step": k, "t_s": round(k * self.world.cfg.dt_s, 6), "kind": kind,
                "ids": ids, "detail": detail, "fault": a.index}


    def _arrive(self, f: Arrive, key: tuple[int, ...], k: int) -> dict[str, Any]:
        """Set f's robots down beside the swarm (seeded by (seed, f's stream key, k)): each
        next to a running robot drawn at random, 1.5..near_m m from it and >= 1 m from
        every body; then they are served from this tick on."""
        rng = fault_rng(self.seed, key, k)
        w = self.world
        poses: dict[str, list[float]] = {}
        anchors: dict[str, int] = {}
        for i in f.ids:
            if not can_apply(self.state[i], StateEvent.ARRIVE):
                continue  # cannot happen with a checked plan (no fault names it before)
            running = [j for j in self.stepped if w.present[j]]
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
            w.place(i, float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)))
            self.state[i] = next_state(self.state[i], StateEvent.ARRIVE)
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
