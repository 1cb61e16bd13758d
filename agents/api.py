"""The controller API: what a robot's controller receives each tick, what it returns, and the
adapter that runs any controller as the engines' inbox -> outbox robot.

A controller is a class with a `formation` class attribute and two methods:

    reset(setup: Setup) -> None        once, before its first tick (and again after a restart)
    step(obs: Observation) -> Action   once per tick it is served

An Observation holds only what a real robot could know: its id, the tick, the time step, its
odometry (its own last applied command and the pose integrated from those commands alone, in
the frame it started in: never world coordinates), its compass heading, the detections in
sensor range (id, range, bearing) and the broadcasts it heard (sent the tick before). An
Action is a command (v, w, saturated to the speed limits as the motors would), a broadcast
(a msgpack-serialisable map with str keys of at most USER_BC_MAX_BYTES bytes encoded, which
its neighbours hear next tick), optional telemetry (numbers for the recording, never
forwarded) and, for a controller that keeps a formation, what it declares (leader, side,
target) so that the world can score its tracking error on ground truth.

`ControllerRobot` wraps a controller into `step(inbox) -> outbox`, the shape both engines run
(launcher/engine.py in-process, agents/node.py in each robot process), so a controller runs
unchanged in either. The paper's robot is a controller too (agents.robot.PaperController);
its broadcast keeps the paper's wire form (wire.schema.BROADCAST), a user's travels in the
USER_BROADCAST envelope. Whatever a controller does wrong (raises, returns something that is
not an Action, non-finite numbers, a broadcast too big or not serialisable) becomes one
ControllerError whose one-line reason names the controller's own file:line.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import os
import sys
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np

from model.kinematics import DT_S, V_MAX_MPS, W_MAX_RPS
from wire.messages import (
    MAX_ID,
    WireError,
    check_user_map,
    check_user_telemetry,
)
from wire.schema import MAX_REASON_CHARS, USER_BC_MAX_BYTES

__all__ = ["USER_BC_MAX_BYTES", "Action", "Controller", "ControllerError", "ControllerRobot",
           "Detection", "Observation", "Odometry", "Setup", "load_controller"]

class Detection(NamedTuple):
    """A robot within sensor range: its id, range (m) and bearing (rad, own frame, eq. 2)."""

    id: int
    range_m: float
    bearing_rad: float


@dataclass(frozen=True, slots=True)
class Odometry:
    """Dead reckoning from the robot's own commands: the command applied last tick (after
    saturation) and the pose integrated from every command since reset, eq. (1), in the
    frame the robot started in (x ahead, y left, theta 0 at the start)."""

    v_mps: float = 0.0
    w_rps: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Observation:
    """What robot `id` may know at `tick` (see the module docstring)."""

    id: int
    tick: int
    t_s: float
    dt_s: float
    heading_rad: float  # compass: the robot's own heading, wrapped to [-pi, pi)
    odometry: Odometry
    detections: tuple[Detection, ...]  # nearest first is not promised: the world's order
    heard: Mapping[int, Mapping[str, Any]]  # sender id -> its broadcast, for robots sensed


@dataclass(frozen=True, slots=True)
class Action:
    """A controller's answer to one tick. v_mps is clipped to [0, v_max], w_rps to
    [-w_max, w_max] (Setup has the limits). leader/side/target declare a formation role:
    side +1 left wing, -1 right, 0 none; target the id whose slot (behind it, on my side,
    at the formation spacing) I track, None for none."""

    v_mps: float
    w_rps: float
    broadcast: Mapping[str, Any] = field(default_factory=dict)
    telemetry: Mapping[str, float] = field(default_factory=dict)
    leader: bool = False
    side: int = 0
    target: int | None = None


@dataclass(frozen=True)
class Setup:
    """What a controller learns once, at reset: its id, the swarm size, its own random
    stream (a function of the run's seed and its id only: the same in both engines), the
    user's parameters (--controller-params), whether this is a restart (a fault), and the
    time step and speed limits of the body."""

    robot_id: int
    n_robots: int
    rng: np.random.Generator
    params: Mapping[str, Any] = field(default_factory=dict)
    restarted: bool = False
    dt_s: float = DT_S
    v_max_mps: float = V_MAX_MPS
    w_max_rps: float = W_MAX_RPS


@runtime_checkable
class Controller(Protocol):
    """The protocol every controller implements (the paper's included)."""

    formation: ClassVar[bool]  # True: scored as a formation (it declares target and side),
    # False: scored by the flocking metrics (world/flockmetrics.py)

    def reset(self, setup: Setup) -> None:
        ...

    def step(self, obs: Observation) -> Action:
        ...


class ControllerError(Exception):
    """A controller failed; `reason` is one line (file:line: error), `tick` when."""

    def __init__(self, reason: str, tick: int) -> None:
        super().__init__(reason)
        self.reason = reason[:MAX_REASON_CHARS]
        self.tick = tick


# -- loading ----------------------------------------------------------------------------------
class ControllerLoadError(ValueError):
    """`--controller` names nothing that runs; the message is one line."""


def load_controller(name: str) -> type:
    """The class named by "package.module:Class" or "path/to/file.py:Class" (a path is
    resolved from the current folder), checked to be a Controller; ControllerLoadError
    (one line) otherwise."""
    mod_name, sep, cls_name = name.rpartition(":")
    if not sep or not mod_name or not cls_name.isidentifier():
        raise ControllerLoadError(f"--controller must be module:Class or file.py:Class, "
                                  f"got {name!r}")
    try:
        module = _import(mod_name)
    except ControllerLoadError:
        raise
    except Exception as exc:  # noqa: BLE001 - a user's module failing at import
        raise ControllerLoadError(f"controller {name}: importing {mod_name} failed: "
                                  f"{_where(exc)}") from None
    cls = getattr(module, cls_name, None)
    if not isinstance(cls, type):
        raise ControllerLoadError(f"controller {name}: {mod_name} has no class {cls_name}")
    missing = [m for m in ("reset", "step") if not callable(getattr(cls, m, None))]
    if missing:
        raise ControllerLoadError(f"controller {name} is not a Controller: it has no "
                                  f"{' and no '.join(missing)} method (docs/controllers.md)")
    if not isinstance(getattr(cls, "formation", None), bool):
        raise ControllerLoadError(f"controller {name} is not a Controller: it needs a class "
                                  "attribute formation = True or False (docs/controllers.md)")
    return cls


def _import(mod_name: str) -> Any:
    if mod_name.endswith(".py") or os.sep in mod_name:
        path = Path(mod_name).resolve()
        if not path.is_file():
            raise ControllerLoadError(f"controller file {mod_name} not found")
        key = f"bso_user_controller_{abs(hash(str(path)))}"
        if key in sys.modules:
            return sys.modules[key]
        spec = importlib.util.spec_from_file_location(key, path)
        if spec is None or spec.loader is None:
            raise ControllerLoadError(f"controller file {mod_name} is not a Python module")
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[key]
            raise
        return module
    try:
        return importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and mod_name.startswith(exc.name):
            raise ControllerLoadError(f"controller module {mod_name} not found (is its folder "
                                      "on PYTHONPATH?)") from None
        raise


def _where(exc: BaseException, prefer: str | None = None) -> str:
    """One line for an exception: file:line of the innermost frame in `prefer` (the
    controller's source file) or else the innermost frame, then the error."""
    frames = traceback.extract_tb(exc.__traceback__)
    want = None if prefer is None else os.path.abspath(prefer)
    mine = [f for f in frames if want is not None and os.path.abspath(f.filename) == want]
    msg = f"{type(exc).__name__}: {exc}".splitlines()[0] if str(exc) else type(exc).__name__
    if not (mine or frames):
        return msg
    frame = (mine or frames)[-1]
    return f"{_short(frame.filename)}:{frame.lineno}: {msg}"


def _short(path: str) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return path
    return path if rel.startswith("..") else rel


# -- the adapter ----------------------------------------------------------------------------
RobotFactory = Callable[[int, bool], "ControllerRobot"]


class ControllerRobot:
    """A controller as the engines' robot: `step(inbox) -> outbox` (wire dicts).

    paper=True: the controller speaks the paper's broadcast and telemetry (PaperController),
    passed through unchanged; else its broadcast goes in the USER_BROADCAST envelope and
    everything it returns is checked here, raising ControllerError."""

    def __init__(self, cls: type, setup: Setup, paper: bool = False) -> None:
        self.id, self.setup, self.paper = setup.robot_id, setup, paper
        self.seq = 0
        self._odo = Odometry()
        self._src = _source_file(cls)
        self.error: ControllerError | None = None
        self.controller: Any = None
        try:
            self.controller = cls()
            self.controller.reset(setup)
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - the user's code: reported
            # at its first tick (Ctrl-C still ends the run)
            self.error = ControllerError(f"reset: {_where(exc, self._src)}", 0)

    # the two halves of a step (the PettingZoo environment calls them apart)
    def observe(self, inbox: dict[str, Any]) -> Observation:
        """The inbox as an Observation (and the inbox's broadcasts as the senders sent them)."""
        bcs = inbox["bc"]
        heard = dict(bcs) if self.paper else {j: bc["u"] for j, bc in bcs}  # [id, bc] pairs
        # the decoded inbox's entries are already [int, float, float] (wire.messages)
        return Observation(self.id, int(inbox["tick"]), float(inbox["t"]), self.setup.dt_s,
                           float(inbox["heading"]), self._odo,
                           tuple(map(_detection, inbox["det"])), heard)

    def act(self, obs: Observation, action: Any) -> dict[str, Any]:
        """The outbox of `action` at obs.tick; raises ControllerError on a bad action."""
        v, w = self._command(obs.tick, action)
        self._integrate(v, w)
        self.seq += 1
        if self.paper:
            return {"id": self.id, "seq": self.seq, "tick": obs.tick, "cmd": [v, w],
                    "bc": action.broadcast, "tel": action.telemetry}
        return {"id": self.id, "seq": self.seq, "tick": obs.tick, "cmd": [v, w],
                "bc": self._envelope(obs.tick, action),
                "tel": {"e": None, "gains": None, "fbest": None, "fmean": None,
                        "u": self._telemetry(obs.tick, action)}}

    def step(self, inbox: dict[str, Any]) -> dict[str, Any]:
        tick = int(inbox["tick"])
        if self.error is not None:
            raise ControllerError(self.error.reason, tick)
        obs = self.observe(inbox)
        try:
            action = self.controller.step(obs)
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - the user's code, one line
            raise ControllerError(f"step: {_where(exc, self._src)}", tick) from None
        return self.act(obs, action)

    # -- checks -------------------------------------------------------------------------------
    def _command(self, tick: int, action: Any) -> tuple[float, float]:
        if not isinstance(action, Action):
            raise ControllerError(f"step returned {type(action).__name__} "
                                  f"{_brief(action)}, not an Action", tick)
        if self.paper:
            return action.v_mps, action.w_rps
        v, w = action.v_mps, action.w_rps
        for name, x in (("v_mps", v), ("w_rps", w)):
            if not _real(x) or not math.isfinite(x):
                raise ControllerError(f"step returned Action.{name} = {_brief(x)}, not a "
                                      "finite number", tick)
        s = self.setup
        return (min(max(float(v), 0.0), s.v_max_mps),
                min(max(float(w), -s.w_max_rps), s.w_max_rps))

    def _envelope(self, tick: int, a: Action) -> dict[str, Any]:
        if type(a.leader) is not bool or a.side not in (-1, 0, 1) or type(a.side) is bool \
                or not (a.target is None or (type(a.target) is int and 0 <= a.target <= MAX_ID)):
            raise ControllerError(f"step returned leader={a.leader!r}, side={a.side!r}, "
                                  f"target={a.target!r}: leader is a bool, side -1, 0 or 1, "
                                  "target None or a robot id", tick)
        u = dict(a.broadcast) if isinstance(a.broadcast, Mapping) else a.broadcast
        try:
            check_user_map(u)
        except WireError as exc:
            raise ControllerError(f"step returned a bad broadcast: {exc}", tick) from None
        return {"role": "leader" if a.leader else "follower", "side": int(a.side),
                "target": -1 if a.target is None else a.target, "epoch": 0,
                "lid": self.id if a.leader else -1, "cand": -1, "u": u}

    def _telemetry(self, tick: int, a: Action) -> dict[str, float]:
        t = dict(a.telemetry) if isinstance(a.telemetry, Mapping) else a.telemetry
        try:
            return check_user_telemetry({k: float(v) if _real(v) else v for k, v in t.items()}
                                        if type(t) is dict else t)
        except WireError as exc:
            raise ControllerError(f"step returned bad telemetry: {exc}", tick) from None

    def _integrate(self, v: float, w: float) -> None:
        o, dt = self._odo, self.setup.dt_s
        th = math.remainder(o.theta_rad + w * dt, 2.0 * math.pi)
        self._odo = Odometry(v, w, o.x_m + v * math.cos(o.theta_rad) * dt,
                             o.y_m + v * math.sin(o.theta_rad) * dt, th)


_detection = Detection._make


def _real(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def _brief(x: Any) -> str:
    r = repr(x)
    return r if len(r) <= 60 else r[:57] + "..."


def _source_file(cls: type) -> str | None:
    try:
        return inspect.getsourcefile(cls)
    except TypeError:
        return None
