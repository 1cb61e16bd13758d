"""Repeated faults (scenarios/*-leader-losses.toml, partition-heal-*.toml,
restart-during-election.toml): each fires as planned in simulate, and one equals its
lockstep spawn run bit for bit. The measurements over 10 seeds are
scripts/repeated_faults.py's (docs/faults.md); these runs are shorter (N = 11)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from launcher.engine import run_inprocess
from model.faultplan import load_scenario
from model.spec import spec_for

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
sys.path.insert(0, str(ROOT / "scripts"))


def simulate(name: str, n: int, steps: int, seed: int = 1, route: str = "straight",
             ) -> dict[str, Any]:
    plan = load_scenario(SCEN / f"{name}.toml")
    return run_inprocess(spec_for(n, steps, seed, route, faults=plan), None)


def test_the_measured_scenarios_fit_their_runs() -> None:
    from repeated_faults import SCENARIOS

    for f, n, _route, steps in SCENARIOS.values():
        load_scenario(SCEN / f).check(n, steps)
    assert {f for f, *_ in SCENARIOS.values()} <= {p.name for p in SCEN.glob("*.toml")}


@pytest.mark.parametrize("name,steps,losses", [("two-leader-losses", 1200, 2),
                                               ("three-leader-losses", 1700, 3)])
def test_leader_losses_in_a_row_each_take_the_new_leader(name: str, steps: int,
                                                         losses: int) -> None:
    """Each "leader" crash kills the robot elected after the one before (a different robot
    each time), an election settles after each, and one leader runs at the end; the bodies
    stay, sensed by the running robots."""
    s = simulate(name, 11, steps)
    crashes = [e for e in s["events"] if e["kind"] == "crash"]
    assert len(crashes) == losses and all(len(e["ids"]) == 1 for e in crashes)
    dead = [e["ids"][0] for e in crashes]
    assert len(set(dead)) == losses
    for f in s["faults"]:
        assert f["leadership"] and f["leaders_at_step"] == [] and f["election_s"] is not None
    assert len(s["leaders_over_time"][-1][1]) == 1
    assert all(s["bodies"][str(i)]["present"] and s["bodies"][str(i)]["seen_by"]
               for i in dead)
    assert {"slots", "stalled", "slot_problems"} <= set(s)


@pytest.mark.parametrize("name,heal", [("partition-heal-running", 550),
                                       ("partition-heal-ended", 1000)])
def test_a_partition_elects_a_leader_per_side_then_heals_to_one(name: str, heal: int) -> None:
    s = simulate(name, 11, 1500)
    assert [(e["step"], e["kind"]) for e in s["events"]] == [(300, "partition"), (heal, "heal")]
    during = [ls for k, ls in s["leaders_over_time"] if 300 <= k < heal]
    assert any(len(ls) == 2 for ls in during)  # the cut-off side elected its own
    assert len(s["leaders_over_time"][-1][1]) == 1


def test_a_restart_lands_inside_the_election() -> None:
    """The leader loss is noticed before robot 5 comes back and nobody leads yet when it
    does (the election window of the loss ends at the restart, so the claim is read from
    leaders_over_time); then one leader, robot 5 running."""
    s = simulate("restart-during-election", 11, 1200)
    (lead,) = [f for f in s["faults"] if f["kind"] == "crash" and f["step"] == 400]
    assert lead["detection_step"] < 415
    first_claim = next(k for k, ls in s["leaders_over_time"] if k > 400 and ls)
    assert first_claim > 415
    assert len(s["leaders_over_time"][-1][1]) == 1 and s["robot_states"]["5"] == "running"


def test_restart_during_election_spawn_equals_simulate(tmp_path: Path) -> None:
    args = ["--n", "11", "--steps", "700", "--seed", "2", "--scenario",
            str(SCEN / "restart-during-election.toml")]
    outs = {}
    for cmd in ("simulate", "spawn"):
        p = subprocess.run([sys.executable, "-m", "launcher.cli", cmd, *args, "--out",
                            str(tmp_path / cmd), "--quiet", "--no-record"],
                           capture_output=True, text=True, timeout=280)
        assert p.returncode == 0, p.stderr
        outs[cmd] = json.loads((tmp_path / cmd / "summary.json").read_text())
    a, b = outs["simulate"], outs["spawn"]
    assert a["final_poses"] == b["final_poses"]
    for key in ("leaders_over_time", "faults", "valid_v", "slots", "stalled"):
        assert a[key] == b[key], key
