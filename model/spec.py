"""The run spec: one frozen, typed description of a run, built once, validated once, and
handed whole to every process of the run as one JSON file (`spec.json`).

Everything that decides what a run does is here: its size and length, the seed, the route,
what the robots run (behaviour, tuning, fixed gains, the slot-error filter), the fault plan,
the clock (lockstep or real time), what is recorded, and how processes are started. What a
run's processes need to *find each other* (the run id, the router's endpoint, their own
robot id) is not the run's description: each process gets it as its identity beside the
spec. Re-running a saved `spec.json` (`launcher simulate|spawn --spec FILE`) gives the same
summary, apart from timing.

A spec is checked in `check()`: a bad value raises SpecError with one line that names the
field (the command line prints it and exits 2).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from model.faultplan import FaultError, FaultPlan
from model.routes import ROUTE_NAMES

SPEC_SCHEMA = 1  # bump when a field changes meaning
BEHAVIOURS = ("formation", "flocking")
TUNINGS = ("bso", "fixed", "pso", "random")  # pso, random: baseline online tuners
CONTROLS = ("paper", "robust")
TARGET_FILTERS = ("ema", "kalman")  # agents.robot.TARGET_FILTERS
ABLATIONS = ("prog", "offsets", "claims")  # agents.robot.ABLATIONS (docs/method.md)
ROBUST_ERROR_FILTER = 0.3  # --control robust: the slot-error filter unless one is given


def default_filter(mode: str) -> float:
    """The slot-error filter weight of a control mode when none is given: 1 (no filter,
    the paper's) for paper, ROBUST_ERROR_FILTER for robust."""
    return ROBUST_ERROR_FILTER if mode == "robust" else 1.0


def default_target_filter(mode: str) -> str:
    """How a control mode smooths its target's detections when not told: the slot-error
    filter ("ema", of weight error_filter) for paper, the Kalman filter for robust."""
    return "kalman" if mode == "robust" else "ema"

MAX_ROBOTS = 1000  # the CLI's bound (a larger start is refused by placement, one line)
INBOXES_DEFAULT = (0, 1)  # robots whose inbox lines the recording draws: the leader, robot 1
GAINS = 9  # kp, ki, kd for each of x, y, theta (eqs. 11-14)


class SpecError(ValueError):
    """A run spec that cannot run; the message is one line naming the field."""


@dataclass(frozen=True)
class ControlSpec:
    """What every robot runs."""

    behaviour: str = "formation"
    tuning: str = "bso"  # bso: online BSO-OS (the paper); fixed; pso, random: baselines
    fixed_gains: tuple[float, ...] | None = None  # tuning "fixed": 9 gains (None: default set)
    error_filter: float = 1.0  # weight of a new slot-error measurement; 1 = no filter (paper)
    switch_margin: float = 0.1  # online tuners: adopt the optimizer's best when this much
    # better than the gains in use (0: every update, the paper's Algorithm 3)
    mode: str = "paper"  # --control: paper, the published method; robust (docs/robust.md)
    ignore: tuple[str, ...] = ()  # --ablate: broadcast fields beyond the paper's left unused
    controller: str | None = None  # a user's controller, "module:Class" or "file.py:Class"
    # (agents/api.py, docs/controllers.md); None: the paper's robot
    controller_params: dict[str, Any] | None = None  # its Setup.params (a JSON object)
    target_filter: str | None = None  # --target-filter: ema (the slot-error filter),
    # kalman (agents.tracking: the target as a unicycle of unknown speed; docs/robust.md);
    # None: the mode's (default_target_filter)

    @property
    def filter_kind(self) -> str:
        """The target filter this run uses (target_filter, or the mode's default)."""
        return self.target_filter or default_target_filter(self.mode)

    @property
    def user(self) -> bool:
        """A user's controller: broadcasts travel in the user envelope (wire.schema)."""
        return self.controller is not None


@dataclass(frozen=True)
class ClockSpec:
    rate_hz: float | None = None  # None: lockstep (reproducible); else real time on the wall

    @property
    def name(self) -> str:
        return "lockstep" if self.rate_hz is None else f"realtime {self.rate_hz} Hz"


@dataclass(frozen=True)
class RecordSpec:
    enabled: bool = True  # write DIR/run.rrd (docs/recording.md)
    inboxes: tuple[int, ...] | None = INBOXES_DEFAULT  # None: every robot's inbox lines


@dataclass(frozen=True)
class ProcessSpec:
    """How `spawn` starts robot processes (no effect on results)."""

    zygote: bool = True  # fork robots from a preloaded server (False: one exec each)
    noop: bool = False  # robots answer with a canned outbox (the messaging ceiling)
    # world shards (docs/scaling.md): K world processes, each owning a region of the plane
    shards: int = 1  # 1: one world process
    shard_cell_m: float = 10.0  # side of the grid cells that are assigned to shards (m)
    rebalance_every: int = 50  # ticks between re-cuts of the cells by robot counts (0: never)
    shard_blocks: int = 1  # runs of cells per shard, dealt round robin (1: contiguous regions;
    # 0: a checkerboard, cell (column + row) mod K, no cut by counts)


@dataclass(frozen=True)
class RunSpec:
    n: int = 21
    steps: int = 600
    seed: int = 1
    route: str = "straight"
    control: ControlSpec = field(default_factory=ControlSpec)
    faults: FaultPlan = field(default_factory=FaultPlan)
    clock: ClockSpec = field(default_factory=ClockSpec)
    record: RecordSpec = field(default_factory=RecordSpec)
    processes: ProcessSpec = field(default_factory=ProcessSpec)

    # -- checks -----------------------------------------------------------------------------
    def check(self) -> RunSpec:
        """Raise SpecError (one line) unless every field can run; return self."""
        _int_in("n", self.n, 1, MAX_ROBOTS)
        _int_in("steps", self.steps, 1, None)
        _int_in("seed", self.seed, 0, None)
        _choice("route", self.route, ROUTE_NAMES)
        c = self.control
        _choice("control.behaviour", c.behaviour, BEHAVIOURS)
        _choice("control.tuning", c.tuning, TUNINGS)
        _choice("control.mode", c.mode, CONTROLS)
        if c.target_filter is not None:
            _choice("control.target_filter", c.target_filter, TARGET_FILTERS)
        for a in c.ignore:
            _choice("control.ignore", a, ABLATIONS)
        if c.fixed_gains is not None and (len(c.fixed_gains) != GAINS or not all(
                _finite(g) and g >= 0 for g in c.fixed_gains)):
            raise SpecError(f"control.fixed_gains must be {GAINS} finite numbers >= 0, got "
                            f"{list(c.fixed_gains)}")
        if not (_finite(c.error_filter) and 0 < c.error_filter <= 1):
            raise SpecError(f"control.error_filter must be in (0, 1], got {c.error_filter}")
        if not (_finite(c.switch_margin) and 0 <= c.switch_margin < 1):
            raise SpecError(f"control.switch_margin must be in [0, 1), got {c.switch_margin}")
        _check_controller(c)
        r = self.clock.rate_hz
        if r is not None and not (_finite(r) and 0 < r <= 1e6):
            raise SpecError(f"clock.rate_hz must be > 0 (or null: lockstep), got {r}")
        ib = self.record.inboxes
        if ib is not None and any(not 0 <= i < self.n for i in ib):
            raise SpecError(f"record.inboxes must be robot ids in [0, {self.n - 1}], got "
                            f"{list(ib)}")
        _check_shards(self)
        try:
            self.faults.check(self.n, self.steps)
        except FaultError as exc:
            raise SpecError(str(exc)) from None
        return self

    # -- what a summary says of its run -----------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """The run's options as summary.json has always listed them."""
        from model.kinematics import DT_S

        c = self.control
        return {"n_robots": self.n, "steps": self.steps, "seed": self.seed, "dt_s": DT_S,
                "route": self.route, "behaviour": c.behaviour, "tuning": c.tuning,
                "error_filter": c.error_filter, "switch_margin": c.switch_margin,
                "control": c.mode, **({"ablate": list(c.ignore)} if c.ignore else {}),
                **({"controller": c.controller} if c.controller is not None else {}),
                **({"target_filter": c.filter_kind} if c.filter_kind != "ema" else {})}

    # -- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = {"schema": SPEC_SCHEMA, **{f.name: getattr(self, f.name)
                                       for f in dataclasses.fields(self)}}
        for name in ("control", "clock", "record", "processes"):
            d[name] = _listify(dataclasses.asdict(d[name]))
        d["faults"] = self.faults.describe()
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"

    def save(self, path: Path) -> None:
        path.write_text(self.to_json())

    @staticmethod
    def from_dict(d: Any) -> RunSpec:
        """A checked spec from its dict form; unknown or mistyped keys raise SpecError."""
        if not isinstance(d, dict):
            raise SpecError(f"a run spec is a JSON object, got {type(d).__name__}")
        d = dict(d)
        schema = d.pop("schema", SPEC_SCHEMA)
        if schema != SPEC_SCHEMA:
            raise SpecError(f"spec schema {schema!r} is not {SPEC_SCHEMA} (this version)")
        top = {f.name: f for f in dataclasses.fields(RunSpec)}
        _no_extra("spec", d, top)
        args: dict[str, Any] = {}
        for name in ("n", "steps", "seed"):
            if name in d:
                args[name] = _as_int(name, d[name])
        if "route" in d:
            args["route"] = _as_str("route", d["route"])
        sections = {"control": ControlSpec, "clock": ClockSpec, "record": RecordSpec,
                    "processes": ProcessSpec}
        for name, cls in sections.items():
            if name in d:
                args[name] = _section(name, cls, d[name])
        if "faults" in d:
            try:
                args["faults"] = FaultPlan.from_json(json.dumps(d["faults"]))
            except FaultError as exc:
                raise SpecError(f"faults: {exc}") from None
            except (TypeError, AttributeError):
                raise SpecError("faults must be a list of fault tables") from None
        return RunSpec(**args).check()

    @staticmethod
    def from_json(text: str) -> RunSpec:
        try:
            d = json.loads(text)
        except ValueError as exc:
            raise SpecError(f"not JSON: {exc}") from None
        return RunSpec.from_dict(d)

    @staticmethod
    def load(path: Path) -> RunSpec:
        try:
            text = path.read_text()
        except OSError as exc:
            raise SpecError(f"spec {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise SpecError(f"spec {path}: not a text file") from None
        try:
            return RunSpec.from_json(text)
        except SpecError as exc:
            raise SpecError(f"spec {path}: {exc}") from None


# -- helpers ---------------------------------------------------------------------------------
def _finite(v: Any) -> bool:
    return type(v) in (int, float) and math.isfinite(v)


def _check_controller(c: ControlSpec) -> None:
    """The controller's name and params as data (whether it loads is the launcher's check,
    agents.api.load_controller: the model imports nothing of ours)."""
    if c.controller is not None:
        mod, sep, cls = c.controller.rpartition(":") if isinstance(c.controller, str) \
            else ("", "", "")
        if not (sep and mod and cls.isidentifier()):
            raise SpecError("control.controller must be \"module:Class\" or \"file.py:Class\", "
                            f"got {c.controller!r}")
    p = c.controller_params
    if p is not None:
        if c.controller is None:
            raise SpecError("control.controller_params needs control.controller")
        if not isinstance(p, dict):
            raise SpecError(f"control.controller_params must be a JSON object, got {p!r}")
        try:
            json.dumps(p, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise SpecError(f"control.controller_params is not JSON: {exc}") from None


def _int_in(name: str, v: Any, lo: int, hi: int | None) -> None:
    if type(v) is not int or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise SpecError(f"{name} must be an integer {rng}, got {v!r}")


def _choice(name: str, v: Any, choices: tuple[str, ...]) -> None:
    if v not in choices:
        raise SpecError(f"{name} must be one of {', '.join(choices)}, got {v!r}")


def _as_int(name: str, v: Any) -> int:
    if type(v) is not int:
        raise SpecError(f"{name} must be an integer, got {v!r}")
    return v


def _as_str(name: str, v: Any) -> str:
    if not isinstance(v, str):
        raise SpecError(f"{name} must be a string, got {v!r}")
    return v


MAX_SHARDS = 64
SHARD_INTS = ("shards", "rebalance_every", "shard_blocks")


def _check_shards(spec: RunSpec) -> None:
    """processes.shards and its rule (docs/scaling.md); what shards cannot reproduce yet."""
    p = spec.processes
    _int_in("processes.shards", p.shards, 1, MAX_SHARDS)
    _int_in("processes.rebalance_every", p.rebalance_every, 0, None)
    _int_in("processes.shard_blocks", p.shard_blocks, 0, 1000)
    if not (_finite(p.shard_cell_m) and 0.05 <= p.shard_cell_m <= 1e4):
        raise SpecError(f"processes.shard_cell_m must be in [0.05, 10000] m, got "
                        f"{p.shard_cell_m!r}")
    if p.shards == 1:
        return
    if spec.clock.rate_hz is not None:
        raise SpecError("processes.shards > 1 runs in lockstep only (no clock.rate_hz)")
    if spec.control.controller is not None:
        raise SpecError("processes.shards > 1 does not carry a user controller's broadcasts "
                        "yet (docs/scaling.md)")
    for kind, what in (("noise", "sensor noise"), ("dropout", "detection dropout"),
                       ("actuation", "wheel slip")):
        if spec.faults.has(kind):
            raise SpecError(f"processes.shards > 1 cannot reproduce {what} yet (its stream "
                            "is drawn over all pairs or robots in one order; docs/scaling.md)")


def _listify(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _no_extra(where: str, d: dict[str, Any], allowed: Any) -> None:
    extra = sorted(set(d) - set(allowed))
    if extra:
        raise SpecError(f"{where}: unknown key {extra[0]!r}; keys: {', '.join(sorted(allowed))}")


def _section(name: str, cls: type, d: Any) -> Any:
    """A section dataclass from its dict: known keys only, each of its field's JSON type."""
    if not isinstance(d, dict):
        raise SpecError(f"{name} must be an object, got {d!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _no_extra(name, d, fields)
    args: dict[str, Any] = {}
    for key, v in d.items():
        where = f"{name}.{key}"
        default = fields[key].default
        if default is dataclasses.MISSING:
            default = None
        if key == "controller":
            if v is not None:
                v = _as_str(where, v)
        elif key == "controller_params":
            if v is not None and not isinstance(v, dict):
                raise SpecError(f"{where} must be a JSON object or null, got {v!r}")
        elif isinstance(default, bool) or key in ("enabled", "zygote", "noop"):
            if type(v) is not bool:
                raise SpecError(f"{where} must be true or false, got {v!r}")
        elif isinstance(default, str):
            v = _as_str(where, v)
        elif key == "ignore":
            if not isinstance(v, list) or any(not isinstance(x, str) for x in v):
                raise SpecError(f"{where} must be a list of names, got {v!r}")
            v = tuple(v)
        elif isinstance(default, int) and key in SHARD_INTS:
            v = _as_int(where, v)
        elif key in ("fixed_gains", "inboxes"):
            if v is not None:
                if not isinstance(v, list) or any(type(x) not in (int, float) for x in v):
                    raise SpecError(f"{where} must be a list of numbers or null, got {v!r}")
                v = tuple(int(x) if key == "inboxes" else float(x) for x in v)
                if key == "inboxes" and any(x != y for x, y in zip(v, d[key], strict=True)):
                    raise SpecError(f"{where} must be a list of integer robot ids, got {d[key]!r}")
        elif v is not None and type(v) not in (int, float):
            raise SpecError(f"{where} must be a number, got {v!r}")
        elif v is not None:
            v = float(v)
        args[key] = v
    return cls(**args)


def spec_for(n: int, steps: int, seed: int, route: str = "straight", *,
             faults: FaultPlan | None = None, record: bool = False,
             inboxes: tuple[int, ...] | None = INBOXES_DEFAULT, rate_hz: float | None = None,
             **control: Any) -> RunSpec:
    """A checked spec in one call, for scripts and tests: `control` takes ControlSpec's
    fields (behaviour, tuning, fixed_gains, error_filter, switch_margin, mode; error_filter
    defaults to the mode's, default_filter); recording is off unless asked."""
    if "fixed_gains" in control and control["fixed_gains"] is not None:
        control["fixed_gains"] = tuple(control["fixed_gains"])
    if "ignore" in control:
        control["ignore"] = tuple(control["ignore"])
    if "error_filter" not in control:
        control["error_filter"] = default_filter(control.get("mode", "paper"))
    return RunSpec(n=n, steps=steps, seed=seed, route=route, control=ControlSpec(**control),
                   faults=faults or FaultPlan(), clock=ClockSpec(rate_hz),
                   record=RecordSpec(record, inboxes)).check()
