"""The controller API (agents/api.py): a user's controller runs in both engines with equal
results, is checked once when the run is made, and whatever it does wrong is reported once
per robot, with its own file:line, while the rest of the run goes on. The spawn tests start
real robot processes over a real Zenoh session on loopback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.api import Action, ControllerError, ControllerRobot, Observation, Setup
from launcher.engine import run_inprocess
from model.spec import RunSpec, spec_for

ROOT = Path(__file__).resolve().parents[1]
BAD = str(ROOT / "tests" / "ctl_bad.py")
pytestmark = pytest.mark.timeout(300)


def launcher(*argv: str, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "launcher.cli", *argv, "--out", str(out),
                           "--quiet", "--no-record"], capture_output=True, text=True,
                          cwd=ROOT, timeout=240)


def summary(out: Path) -> dict[str, Any]:
    return dict(json.loads((out / "summary.json").read_text()))


def max_pose_diff(a: dict[str, Any], b: dict[str, Any]) -> float:
    pa, pb = a["final_poses"], b["final_poses"]
    assert pa.keys() == pb.keys()
    return max(abs(x - y) for k in pa for x, y in zip(pa[k], pb[k], strict=True))


# -- both engines, equal results --------------------------------------------------------------
@pytest.mark.parametrize(("controller", "n", "steps"), [
    ("examples.flocking:Reynolds", 21, 300), ("examples.consensus:HeadingConsensus", 11, 200)])
def test_example_runs_equal_in_both_engines(controller: str, n: int, steps: int,
                                            tmp_path: Path) -> None:
    runs = {}
    for engine in ("simulate", "spawn"):
        p = launcher(engine, "--controller", controller, "--n", str(n), "--steps", str(steps),
                     out=tmp_path / engine)
        assert p.returncode == 0, p.stderr[-2000:]
        runs[engine] = summary(tmp_path / engine)
    sim, spawn = runs["simulate"], runs["spawn"]
    assert max_pose_diff(sim, spawn) <= 1e-9
    assert sim["controller"] == controller and sim["behaviour"] == "flocking"
    assert sim["flocking"] == spawn["flocking"] and sim["controller_errors"] == []
    assert sim["flocking"]["order_parameter_final"] > 0.8  # they do flock / agree
    assert all(p.get("exit_code") == 0 for p in spawn["processes"])


def test_a_formation_controller_gets_formation_metrics() -> None:
    spec = spec_for(5, 150, 2, controller=f"{BAD}:Chain", behaviour="formation")
    s = run_inprocess(spec, None)
    assert s["behaviour"] == "formation" and "flocking" not in s
    assert s["mean_error_m"] is not None and math.isfinite(s["mean_error_m"])
    assert s["final_targets"] == {"1": 0, "2": 1, "3": 2, "4": 3}
    assert s["final_sides"] == {"1": 1, "2": -1, "3": 1, "4": -1}


def test_faults_apply_to_a_user_controller() -> None:
    """A crash and message loss, planned in the spec, in a user's run: the crashed robot's
    body stops and the loss is seeded (two runs are equal)."""
    a = launcher_sim(["--kill", "2@50", "--drop", "0.3"])
    b = launcher_sim(["--kill", "2@50", "--drop", "0.3"])
    assert a["final_poses"] == b["final_poses"]
    assert any(e["kind"] == "crash" and e["ids"] == [2] for e in a["events"])


def launcher_sim(extra: list[str]) -> dict[str, Any]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = launcher("simulate", "--controller", "examples.consensus:HeadingConsensus",
                     "--n", "7", "--steps", "120", *extra, out=Path(tmp))
        assert p.returncode == 0, p.stderr[-2000:]
        return summary(Path(tmp))


# -- checked once: one line, exit 2 -------------------------------------------------------------
@pytest.mark.parametrize(("name", "said"), [
    ("no_such_module:X", "controller module no_such_module not found"),
    ("examples.flocking:Nope", "examples.flocking has no class Nope"),
    (f"{BAD}:NoFormation", "is not a Controller: it needs a class attribute formation"),
    ("tests/none.py:X", "controller file tests/none.py not found"),
    ("examples.flocking", "must be \"module:Class\" or \"file.py:Class\""),
])
def test_a_controller_that_does_not_load_is_one_line(name: str, said: str,
                                                     tmp_path: Path) -> None:
    p = launcher("simulate", "--controller", name, "--n", "3", "--steps", "2", out=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0], p.stderr


def test_behaviour_must_match_the_declaration(tmp_path: Path) -> None:
    p = launcher("simulate", "--controller", "examples.flocking:Reynolds", "--behaviour",
                 "formation", "--n", "3", "--steps", "2", out=tmp_path)
    assert p.returncode == 2 and "declares formation = False" in p.stderr


# -- errors: reported once, the rest goes on ----------------------------------------------------
FAILS = {"1": "raise", "2": "shape", "3": "nan", "4": "big", "5": "unserialisable"}
REASONS = {  # 1: checked exactly below
    2: "step returned tuple (0.1, 0.2, 0.3), not an Action",
    3: "step returned Action.v_mps = nan, not a finite number",
    4: "user broadcast of 2009 bytes exceeds 1024",
    5: "user broadcast is not msgpack-serialisable",
}


def _line(tag: str) -> int:
    return next(i for i, t in enumerate(Path(BAD).read_text().splitlines(), 1) if tag in t)


def _check_errors(s: dict[str, Any]) -> None:
    errs = s["controller_errors"]
    assert [e["id"] for e in errs] == [1, 2, 3, 4, 5] and all(e["tick"] == 8 for e in errs)
    for e in errs:
        if e["id"] == 1:  # the controller's own line and error
            assert e["reason"] == f"step: tests/ctl_bad.py:{_line('BAD-RAISE')}: KeyError: 'y'"
        else:
            assert REASONS[e["id"]] in e["reason"], e
    assert s["steps"] == 60 and not s["interrupted"]


def test_bad_controllers_in_simulate(tmp_path: Path) -> None:
    params = json.dumps({"fail": FAILS, "at": 8})
    p = launcher("simulate", "--controller", "tests/ctl_bad.py:Bad", "--controller-params",
                 params, "--n", "7", "--steps", "60", out=tmp_path)
    assert p.returncode == 1
    s = summary(tmp_path)
    _check_errors(s)
    said = [ln for ln in p.stderr.splitlines() if "controller error" in ln]
    assert len(said) == 5  # once per robot


def test_bad_controllers_in_spawn_match_simulate(tmp_path: Path) -> None:
    """Five robot processes fail five ways at tick 8: each reports once on its status key
    and exits with the controller-error code; the world's summary names each robot and
    why; robots 0 and 6 go on to the end; the same outcome as in one process."""
    params = json.dumps({"fail": FAILS, "at": 8})
    runs = {}
    for engine in ("simulate", "spawn"):
        p = launcher(engine, "--controller", "tests/ctl_bad.py:Bad", "--controller-params",
                     params, "--n", "7", "--steps", "60", out=tmp_path / engine)
        assert p.returncode == 1, p.stderr[-2000:]
        runs[engine] = (summary(tmp_path / engine), p.stderr)
    (sim, _), (spawn, err) = runs["simulate"], runs["spawn"]
    _check_errors(spawn)
    assert spawn["controller_errors"] == sim["controller_errors"]
    assert max_pose_diff(sim, spawn) <= 1e-9
    codes = {p["id"]: p.get("exit_code") for p in spawn["processes"] if p["role"] == "robot"}
    assert codes == {0: 0, 1: 4, 2: 4, 3: 4, 4: 4, 5: 4, 6: 0}
    assert "exit code 4 (controller error)" in err
    assert spawn["end"]["exit_code"] == 1


def test_a_reset_that_raises_fails_that_robot_at_its_first_tick() -> None:
    spec = spec_for(3, 20, 1, controller=f"{BAD}:Bad", controller_params={"fail": {"1": "reset"}},
                    behaviour="flocking")
    s = run_inprocess(spec, None)
    assert s["controller_errors"] == [{"id": 1, "tick": 0, "reason":
                                       f"reset: tests/ctl_bad.py:{_line('BAD-RESET')}: "
                                       "RuntimeError: no config for me"}]


# -- the adapter, unit by unit -------------------------------------------------------------------
class Echo:
    formation = False

    def reset(self, setup: Setup) -> None:
        self.setup = setup
        self.obs: list[Observation] = []

    def step(self, obs: Observation) -> Action:
        self.obs.append(obs)
        return Action(9.0, -9.0, {"k": [1, 2]}, {"x": 3})


def _inbox(tick: int, det: list[list[Any]], bc: list[list[Any]]) -> dict[str, Any]:
    return {"tick": tick, "t": 0.1 * tick, "heading": 0.5, "det": det, "bc": bc}


def test_the_adapter_observes_clips_and_integrates_odometry() -> None:
    rng = np.random.default_rng(0)
    r = ControllerRobot(Echo, Setup(3, 5, rng))
    env = {"role": "follower", "side": 0, "target": -1, "epoch": 0, "lid": -1, "cand": -1,
           "u": {"h": 1.0}}
    out = r.step(_inbox(0, [[1, 2.0, 0.3]], [[1, env]]))
    assert out["cmd"] == [0.5, -2.0]  # saturated to the limits
    assert out["bc"]["u"] == {"k": [1, 2]} and out["tel"]["u"] == {"x": 3.0}
    r.step(_inbox(1, [], []))
    o0, o1 = r.controller.obs
    assert o0.detections[0].id == 1 and o0.heard == {1: {"h": 1.0}}
    assert o0.odometry.v_mps == 0.0 and o1.odometry.v_mps == 0.5 and o1.odometry.w_rps == -2.0
    assert o1.odometry.x_m == pytest.approx(0.05) and o1.odometry.theta_rad == pytest.approx(-0.2)


def test_the_adapter_refuses_bad_formation_declarations() -> None:
    class Side:
        formation = True

        def reset(self, setup: Setup) -> None:
            pass

        def step(self, obs: Observation) -> Action:
            return Action(0.1, 0.0, side=2)

    r = ControllerRobot(Side, Setup(0, 1, np.random.default_rng(0)))
    with pytest.raises(ControllerError, match="side -1, 0 or 1"):
        r.step(_inbox(4, [], []))


def test_a_spec_with_a_controller_round_trips() -> None:
    spec = spec_for(3, 5, 1, controller="examples.flocking:Reynolds",
                    controller_params={"w_alignment": 2.0}, behaviour="flocking")
    assert RunSpec.from_json(spec.to_json()) == spec


# -- recording: a user's broadcast fields and telemetry as per-robot series -----------------------
def test_the_recording_shows_a_user_controllers_numbers(tmp_path: Path) -> None:
    from test_recording import entity_paths, scalars

    got = {}
    for engine in ("simulate", "spawn"):
        out = tmp_path / engine
        p = subprocess.run([sys.executable, "-m", "launcher.cli", engine, "--controller",
                            "examples.flocking:Reynolds", "--n", "5", "--steps", "40",
                            "--out", str(out), "--quiet"], capture_output=True, text=True,
                           cwd=ROOT, timeout=240)
        assert p.returncode == 0, p.stderr[-2000:]
        rrd = out / "run.rrd"
        paths = entity_paths(rrd)
        assert {"/robots/3/broadcast/heading", "/robots/3/telemetry/neighbours",
                "/robots/3/telemetry/steer_rad"} <= paths
        got[engine] = scalars(rrd, "/robots/3/broadcast/heading")
    (ts, vs), (tp, vp) = got["simulate"], got["spawn"]
    assert ts.tolist() == tp.tolist() == list(range(40)) and np.array_equal(vs, vp)
    poses = np.loadtxt(tmp_path / "simulate" / "poses.csv", delimiter=",", skiprows=1)
    theta3 = poses[poses[:, 1] == 3][:, 4]  # the compass heading it broadcast, 4 decimals
    assert np.allclose(vs.ravel(), theta3[:40], atol=1e-4)


def test_a_controller_that_exits_is_a_controller_error() -> None:
    class Quits:
        formation = False

        def reset(self, setup: Setup) -> None:
            pass

        def step(self, obs: Observation) -> Action:
            sys.exit(3)

    r = ControllerRobot(Quits, Setup(0, 1, np.random.default_rng(0)))
    with pytest.raises(ControllerError, match=r"test_controllers.py:\d+: SystemExit: 3") as e:
        r.step(_inbox(2, [], []))
    assert e.value.tick == 2
