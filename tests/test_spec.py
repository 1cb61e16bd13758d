"""The run spec (model/spec.py): built once, checked once, saved by every run as spec.json,
and re-run from that file to the same summary, in both engines."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from golden_runs import normalise

from model.faultplan import Crash, Drop, FaultPlan, Noise
from model.spec import ControlSpec, RunSpec, SpecError, spec_for

pytestmark = pytest.mark.timeout(300)


def cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "launcher.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_round_trip_keeps_every_field() -> None:
    plan = FaultPlan((Crash(30, "leader"), Drop(0, 0.1, until=50, src=(1, 2)),
                      Noise(5, 0.01, 0.002)))
    spec = spec_for(9, 120, 4, "uturn", faults=plan, record=True, inboxes=None, rate_hz=10.0,
                    tuning="fixed", fixed_gains=(1.0,) * 9, error_filter=0.3)
    again = RunSpec.from_json(spec.to_json())
    assert again == spec
    assert json.loads(again.to_json()) == json.loads(spec.to_json())


@pytest.mark.parametrize(("edit", "words"), [
    ({"n": 0}, "n must be an integer in [1,"),
    ({"n": "5"}, "n must be an integer"),
    ({"route": "zigzag"}, "route must be one of"),
    ({"colour": 1}, "unknown key 'colour'"),
    ({"control": {"tuning": "gradient"}}, "control.tuning must be one of"),
    ({"control": {"error_filter": 0}}, "control.error_filter must be in (0, 1]"),
    ({"control": {"fixed_gains": [1, 2]}}, "control.fixed_gains must be 9"),
    ({"clock": {"rate_hz": -1}}, "clock.rate_hz must be > 0"),
    ({"record": {"inboxes": [0, 99]}}, "record.inboxes must be robot ids"),
    ({"record": {"enabled": "yes"}}, "record.enabled must be true or false"),
    ({"faults": [{"kind": "crash", "ids": [7], "step": 5}]}, "not in [0, 4]"),
    ({"schema": 99}, "schema"),
])
def test_a_bad_spec_is_one_line_naming_the_field(edit: dict, words: str) -> None:  # type: ignore[type-arg]
    d = spec_for(5, 100, 1).to_dict()
    for k, v in edit.items():
        d[k] = {**d[k], **v} if isinstance(v, dict) and isinstance(d.get(k), dict) else v
    with pytest.raises(SpecError) as exc:
        RunSpec.from_dict(d)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_spec_is_frozen_and_checked_at_the_boundary() -> None:
    spec = spec_for(5, 10, 1)
    with pytest.raises(AttributeError):
        spec.n = 6  # type: ignore[misc]
    with pytest.raises(SpecError, match="control.behaviour"):
        RunSpec(control=ControlSpec(behaviour="swarming")).check()


def test_simulate_writes_spec_json_and_rerunning_it_gives_the_same_summary(
        tmp_path: Path) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text('[[fault]]\nkind = "drop"\np = 0.1\nstep = 0\n')
    p = cli("simulate", "--n", "7", "--steps", "150", "--seed", "3", "--tuning", "fixed",
            "--error-filter", "0.5", "--kill", "2@60", "--scenario", str(scen), "--no-record",
            "--quiet", "--out", str(tmp_path / "a"))
    assert p.returncode == 0, p.stderr
    spec = RunSpec.load(tmp_path / "a" / "spec.json")
    assert spec.n == 7 and spec.control.tuning == "fixed" and len(spec.faults.faults) == 2
    q = cli("simulate", "--spec", str(tmp_path / "a" / "spec.json"), "--quiet", "--out",
            str(tmp_path / "b"))
    assert q.returncode == 0, q.stderr
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert normalise(a) == normalise(b)
    assert (tmp_path / "b" / "spec.json").read_text() == (tmp_path / "a" / "spec.json").read_text()


def test_spec_with_run_options_is_refused_in_one_line(tmp_path: Path) -> None:
    spec_for(5, 10, 1).save(tmp_path / "spec.json")
    p = cli("simulate", "--spec", str(tmp_path / "spec.json"), "--n", "7", "--out",
            str(tmp_path / "x"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "drop --n" in p.stderr
    (tmp_path / "bad.json").write_text('{"n": 5, "steps": "many"}')
    p = cli("spawn", "--spec", str(tmp_path / "bad.json"), "--out", str(tmp_path / "y"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "steps must be" in p.stderr
    assert not (tmp_path / "y").exists()


def test_spawn_fixed_tuning_equals_simulate(tmp_path: Path) -> None:
    """`spawn --tuning fixed` (robot processes read the gains from the spec) equals
    `simulate` with the same options; a saved spawn spec re-run in simulate too."""
    opts = ["--n", "11", "--steps", "300", "--seed", "1", "--tuning", "fixed", "--quiet",
            "--no-record"]
    p = cli("spawn", *opts, "--out", str(tmp_path / "d"))
    assert p.returncode == 0, p.stderr
    q = cli("simulate", *opts, "--out", str(tmp_path / "i"))
    assert q.returncode == 0, q.stderr
    d, i = (json.loads((tmp_path / x / "summary.json").read_text()) for x in "di")
    assert d["tuning"] == "fixed" and d["mode"] == "distributed"
    diff = max(abs(x - y) for k in d["final_poses"]
               for x, y in zip(d["final_poses"][k], i["final_poses"][k], strict=True))
    assert diff <= 1e-9
    r = cli("simulate", "--spec", str(tmp_path / "d" / "spec.json"), "--quiet", "--out",
            str(tmp_path / "r"))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["final_poses"] == \
        i["final_poses"]


def test_spawn_custom_fixed_gains_reach_the_robot_processes(tmp_path: Path) -> None:
    gains = "0.5,0,0,0.5,0,0,0.5,0,0"
    opts = ["--n", "5", "--steps", "150", "--seed", "2", "--tuning", "fixed", "--fixed-gains",
            gains, "--quiet", "--no-record"]
    assert cli("spawn", *opts, "--out", str(tmp_path / "d")).returncode == 0
    assert cli("simulate", *opts, "--out", str(tmp_path / "i")).returncode == 0
    d, i = (json.loads((tmp_path / x / "summary.json").read_text()) for x in "di")
    assert d["final_poses"] == i["final_poses"]
    default = cli("simulate", *opts[:-4], "--quiet", "--no-record", "--out", str(tmp_path / "z"))
    assert default.returncode == 0
    z = json.loads((tmp_path / "z" / "summary.json").read_text())
    assert z["final_poses"] != i["final_poses"]  # the gains made a difference
