"""A robot's configuration from the run spec: the one place where the spec's `control`
section becomes a RobotConfig and a robot (the run's controller behind the API adapter),
for the in-process engine and the robot process alike."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from agents.robot import (
    ABLATIONS,
    BEHAVIOURS,
    CONTROLS,
    TARGET_FILTERS,
    TUNINGS,
    RobotConfig,
    make_config,
)
from model.spec import ABLATIONS as SPEC_ABLATIONS
from model.spec import BEHAVIOURS as SPEC_BEHAVIOURS
from model.spec import CONTROLS as SPEC_CONTROLS
from model.spec import TARGET_FILTERS as SPEC_TARGET_FILTERS
from model.spec import TUNINGS as SPEC_TUNINGS
from model.spec import RunSpec

if TYPE_CHECKING:
    from agents.api import RobotFactory

assert (BEHAVIOURS, TUNINGS, CONTROLS, ABLATIONS, TARGET_FILTERS) == \
    (SPEC_BEHAVIOURS, SPEC_TUNINGS, SPEC_CONTROLS, SPEC_ABLATIONS, SPEC_TARGET_FILTERS), \
    "spec and robot disagree"


def robot_config(spec: RunSpec) -> RobotConfig:
    c = spec.control
    cfg = make_config(spec.route, c.behaviour, c.tuning, c.error_filter, c.mode, c.ignore,
                      c.filter_kind)
    if c.fixed_gains is not None:
        cfg = replace(cfg, fixed_gains=tuple(c.fixed_gains))
    if c.switch_margin != cfg.tuner.switch_margin:
        cfg = replace(cfg, tuner=replace(cfg.tuner, switch_margin=c.switch_margin))
    return cfg


def robot_factory(spec: RunSpec) -> RobotFactory:
    """`make(robot_id, restarted) -> ControllerRobot` for the run's controller: the paper's
    (PaperController, with the spec's robot configuration) unless spec.control.controller
    names a user's (loaded here, in this process: each robot process imports it itself)."""
    from agents.api import ControllerRobot, Setup, load_controller
    from agents.robot import PaperController, robot_rng

    c = spec.control
    if c.controller is None:
        cls: type = PaperController
        params: dict[str, Any] = {"config": robot_config(spec)}
    else:
        cls, params = load_controller(c.controller), dict(c.controller_params or {})
    paper = cls is PaperController

    def make(robot_id: int, restarted: bool = False) -> ControllerRobot:
        setup = Setup(robot_id, spec.n, robot_rng(spec.seed, robot_id), params, restarted)
        return ControllerRobot(cls, setup, paper=paper)

    return make


def resolve_controller(spec: RunSpec, set_behaviour: bool = False) -> RunSpec:
    """The spec with its controller checked once, here: it loads and is a Controller, and
    the run is scored as it declares (behaviour "formation" if its class says formation =
    True, else "flocking"). set_behaviour: make it so (the command line, no --behaviour
    given); else a mismatch is refused. A file path is made absolute. SpecError, one line."""
    from dataclasses import replace as _replace
    from pathlib import Path

    from agents.api import ControllerLoadError, load_controller
    from agents.robot import PaperController
    from model.spec import SpecError

    c = spec.control
    if c.controller is None:
        return spec
    try:
        cls = load_controller(c.controller)
    except ControllerLoadError as exc:
        raise SpecError(str(exc)) from None
    if cls is PaperController:  # the built-in by name: the default run
        return _replace(spec, control=_replace(c, controller=None, controller_params=None))
    name = c.controller
    mod, _, cls_name = name.rpartition(":")
    if mod.endswith(".py"):
        name = f"{Path(mod).resolve()}:{cls_name}"
    formation: bool = getattr(cls, "formation")  # noqa: B009 - checked by load_controller
    want = "formation" if formation else "flocking"
    if c.behaviour != want and not set_behaviour:
        raise SpecError(f"control.behaviour is {c.behaviour!r} but controller {c.controller} "
                        f"declares formation = {formation} (behaviour {want!r})")
    return _replace(spec, control=_replace(c, controller=name, behaviour=want)).check()
