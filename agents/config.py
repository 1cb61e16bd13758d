"""A robot's configuration from the run spec: the one place where the spec's `control`
section becomes a RobotConfig, for the in-process engine and the robot process alike."""

from __future__ import annotations

from dataclasses import replace

from agents.robot import ABLATIONS, BEHAVIOURS, CONTROLS, TUNINGS, RobotConfig, make_config
from model.spec import ABLATIONS as SPEC_ABLATIONS
from model.spec import BEHAVIOURS as SPEC_BEHAVIOURS
from model.spec import CONTROLS as SPEC_CONTROLS
from model.spec import TUNINGS as SPEC_TUNINGS
from model.spec import RunSpec

assert (BEHAVIOURS, TUNINGS, CONTROLS, ABLATIONS) == \
    (SPEC_BEHAVIOURS, SPEC_TUNINGS, SPEC_CONTROLS, SPEC_ABLATIONS), \
    "spec and robot disagree"


def robot_config(spec: RunSpec) -> RobotConfig:
    c = spec.control
    cfg = make_config(spec.route, c.behaviour, c.tuning, c.error_filter, c.mode, c.ignore)
    if c.fixed_gains is not None:
        cfg = replace(cfg, fixed_gains=tuple(c.fixed_gains))
    if c.switch_margin != cfg.tuner.switch_margin:
        cfg = replace(cfg, tuner=replace(cfg.tuner, switch_margin=c.switch_margin))
    return cfg
