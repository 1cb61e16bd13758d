"""The fault plan: what goes wrong in a run and when, as data (pure: no world, no engine).

A `FaultPlan` is a tuple of faults, parsed from command-line options (`--kill-leader-at`,
`--kill ID@STEP`, `--drop P`, `--latency D`, `--bias`, `--dropout P`, `--slip`) and/or a TOML
scenario file (docs/faults.md),
checked against a run's size and length. world/faults.py applies a plan to a world.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


@dataclass(frozen=True)
class Bias:
    """A constant sensor error from step to until: every detection made by a robot in `ids`
    (None: every robot) reads range + range_m (clipped at 0) and bearing + bearing_rad
    (wrapped), after any noise. Several biases add up."""

    step: int
    range_m: float = 0.0
    bearing_rad: float = 0.0
    until: int | None = None
    ids: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Dropout:
    """From step to until each single detection made by a robot in `ids` (None: all) is
    lost with probability p, seeded: that robot has no range and bearing of that neighbour
    this tick. The neighbour's broadcast still arrives (the radio does not depend on the
    range sensor); it carries no position."""

    step: int
    p: float
    until: int | None = None
    ids: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Actuation:
    """Wheel slip from step to until for robots in `ids` (None: all): the applied speeds are
    v * (1 + v_rel * z1) + v_abs_mps * z2 and w * (1 + w_rel * z3) + w_abs_rps * z4 with
    z ~ N(0, 1) seeded per robot and tick, of the command as saturated, then clipped to the
    speed limits again. Several actuation faults apply one after the other."""

    step: int
    v_rel: float = 0.0
    w_rel: float = 0.0
    v_abs_mps: float = 0.0
    w_abs_rps: float = 0.0
    until: int | None = None
    ids: tuple[int, ...] | None = None


Fault = (Crash | Pause | Restart | Drop | Latency | Partition | Noise | Arrive | BadActor
         | Bias | Dropout | Actuation)
KINDS: dict[str, type] = {"crash": Crash, "pause": Pause, "restart": Restart, "drop": Drop,
                          "latency": Latency, "partition": Partition, "noise": Noise,
                          "arrive": Arrive, "badactor": BadActor, "bias": Bias,
                          "dropout": Dropout, "actuation": Actuation}
BODY_KINDS = ("bias", "dropout", "actuation")  # faults of a robot's own sensor and wheels
MAX_SLIP = 10.0  # the largest sigma an actuation fault may ask (relative, m/s or rad/s)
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

    def stream_keys(self) -> tuple[tuple[int, ...], ...]:
        """Per fault, the key of its random streams: its content digest (fault_digest) and
        how many identical faults come before it in the plan. A fault draws the same numbers
        wherever it stands in the plan, so adding a fault changes no other fault's draws."""
        seen: dict[tuple[int, ...], int] = {}
        keys = []
        for f in self.faults:
            d = fault_digest(f)
            keys.append((*d, seen.get(d, 0)))
            seen[d] = seen.get(d, 0) + 1
        return tuple(keys)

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


DIGEST_WORDS = 4  # 32-bit words of a fault's sha256 kept in its stream key (128 bits)


def fault_digest(f: Fault) -> tuple[int, ...]:
    """A stable identity of a fault's content: the sha256 of its canonical JSON (kind and
    every field, keys sorted, float fields as floats so p = 1 and p = 1.0 are one fault),
    folded to DIGEST_WORDS 32-bit words for a SeedSequence spawn_key."""
    content: dict[str, Any] = {"kind": kind_of(f)}
    for fld in dataclasses.fields(f):
        v = getattr(f, fld.name)
        content[fld.name] = float(v) if fld.type == "float" else v
    text = json.dumps(_jsonable(content), sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(text.encode()).digest()
    return tuple(int.from_bytes(digest[4 * w:4 * w + 4], "big") for w in range(DIGEST_WORDS))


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
    "v_rel": _float, "w_rel": _float, "v_abs_mps": _float, "w_abs_rps": _float,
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
        if f.name in table and not (table[f.name] is None and f.default is None):
            args[f.name] = CONVERTERS[f.name](table[f.name], f.name, where)
        elif f.default is dataclasses.MISSING:
            raise FaultError(f"{where}: missing key {f.name!r}")
    if cls in (Restart, Arrive, Bias, Dropout, Actuation) and args.get("ids") == LEADER:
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


def _numbers(text: str, flag: str, most: int) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if not 1 <= len(vals) <= most or not all(math.isfinite(v) for v in vals):
        raise FaultError(f"{flag} must be {'1 or 2 numbers (a,b)' if most == 2 else 'a number'}"
                         f", got {text!r}")
    return vals


def body_plan_from_options(bias: str | None = None, dropout: str | None = None,
                           slip: str | None = None) -> FaultPlan:
    """The shorthands of the sensor and wheel faults, each for the whole run and every
    robot: `--bias R[,B]` (range bias m, bearing bias rad), `--dropout P` (each detection
    lost with probability P), `--slip REL[,ABS]` (relative sigma of v and w, and an
    additive sigma in m/s and rad/s). Checked here (one line naming the flag)."""
    faults: list[Fault] = []
    if bias is not None:
        r, b = (_numbers(bias, "--bias", 2) + [0.0])[:2]
        if not (abs(r) <= 10.0 and abs(b) <= math.pi):
            raise FaultError(f"--bias needs |range| <= 10 m and |bearing| <= pi, got {bias!r}")
        faults.append(Bias(step=0, range_m=r, bearing_rad=b))
    if dropout is not None:
        (p,) = _numbers(dropout, "--dropout", 1)
        if not 0.0 <= p <= 1.0:
            raise FaultError(f"--dropout must be in [0, 1], got {dropout}")
        faults.append(Dropout(step=0, p=p))
    if slip is not None:
        rel, ab = (_numbers(slip, "--slip", 2) + [0.0])[:2]
        if not (0.0 <= rel <= MAX_SLIP and 0.0 <= ab <= MAX_SLIP):
            raise FaultError(f"--slip sigmas must be in [0, {MAX_SLIP:g}], got {slip!r}")
        faults.append(Actuation(step=0, v_rel=rel, w_rel=rel, v_abs_mps=ab, w_abs_rps=ab))
    return FaultPlan(tuple(faults))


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
    if isinstance(f, Dropout) and not 0.0 <= f.p <= 1.0:
        raise FaultError(f"{where}: p {f.p} is not in [0, 1]")
    if isinstance(f, Bias) and not (abs(f.range_m) <= 10.0 and abs(f.bearing_rad) <= math.pi):
        raise FaultError(f"{where}: bias must have |range_m| <= 10 and |bearing_rad| <= pi")
    if isinstance(f, Actuation) and not all(
            0.0 <= x <= MAX_SLIP for x in (f.v_rel, f.w_rel, f.v_abs_mps, f.w_abs_rps)):
        raise FaultError(f"{where}: actuation sigmas must be in [0, {MAX_SLIP:g}]")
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


