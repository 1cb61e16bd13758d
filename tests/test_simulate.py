"""End to end in one process: the figures the paper's method must reach, determinism, CLI."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.robot import Robot, RobotConfig
from launcher.engine import run_inprocess
from model.spec import spec_for


def simulate(tmp: Path, *args: str) -> dict:  # type: ignore[type-arg]
    cmd = [sys.executable, "-m", "launcher.cli", "simulate", "--out", str(tmp), "--quiet",
           "--no-record", *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads((tmp / "summary.json").read_text())


def test_n11_straight_reaches_the_paper_figures(tmp_path: Path) -> None:
    s = simulate(tmp_path / "a", "--n", "11", "--steps", "1000", "--seed", "1")
    assert s["mode"] == "inprocess" and s["n_robots"] == 11 and s["dt_s"] == 0.1
    assert s["mean_error_m"] <= 0.05
    assert s["min_separation_m"] >= 0.5
    assert s["valid_v"], s["v_problems"]
    assert s["convergence_step"] is not None
    assert s["leader_id_initial"] == s["leader_id_final"] == 0
    assert set(s["final_poses"]) == {str(i) for i in range(11)}
    assert (tmp_path / "a" / "robots.csv").stat().st_size > 0


def test_n51_converges(tmp_path: Path) -> None:
    """N = 51, the paper's largest swarm: 50 followers in a valid V. One seed (3, among the
    quickest, ~30 s of CI); the sweep over 10 seeds is docs/results.md (scalability)."""
    s = simulate(tmp_path / "a", "--n", "51", "--steps", "1500", "--seed", "3")
    assert s["convergence_step"] is not None and s["final_untracked"] == 0
    assert s["valid_v"], s["v_problems"]
    assert s["mean_error_m"] <= 0.05
    assert s["min_separation_m"] >= 0.5
    sides = list(s["final_sides"].values())
    assert min(sides.count(1), sides.count(-1)) >= 15  # two real wings, not one long one


def test_same_seed_same_summary(tmp_path: Path) -> None:
    a = run_inprocess(spec_for(7, 300, 3), tmp_path / "a")
    b = run_inprocess(spec_for(7, 300, 3), tmp_path / "b")
    a.pop("timing"), b.pop("timing")
    assert a == b
    csv_a, csv_b = tmp_path / "a" / "robots.csv", tmp_path / "b" / "robots.csv"
    assert csv_a.read_bytes() == csv_b.read_bytes()
    c = run_inprocess(spec_for(7, 300, 4), None)
    assert c["final_poses"] != a["final_poses"]


@pytest.mark.slow
def test_uturn_converges(tmp_path: Path) -> None:
    s = simulate(tmp_path, "--n", "11", "--steps", "2500", "--seed", "1", "--route", "uturn")
    assert s["valid_v"] and s["convergence_step"] is not None
    assert s["mean_error_m"] <= 0.05 and s["min_separation_m"] >= 0.5


def test_robot_stream_depends_on_seed_and_id_only() -> None:
    a = Robot(3, RobotConfig(), 9, leader=False).rng.random(4).tolist()
    b = Robot(3, RobotConfig(), 9, leader=False).rng.random(4).tolist()
    c = Robot(4, RobotConfig(), 9, leader=False).rng.random(4).tolist()
    assert a == b and a != c


@pytest.mark.parametrize("args,needle", [
    (["--n", "0"], "--n must be in [1, 1000]"),
    (["--steps", "-1"], "--steps must be >= 1"),
    (["--route", "zigzag"], "invalid choice: 'zigzag'"),
    (["--seed", "x"], "--seed must be an integer"),
    (["--bogus"], "unrecognized arguments"),
    (["--error-filter", "0"], "--error-filter must be in (0, 1]"),
])
def test_bad_input_one_line_exit_2(args: list[str], needle: str) -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "simulate", *args],
                       capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr


def test_flocking_mode_aggregates_without_collisions(tmp_path: Path) -> None:
    import csv

    import numpy as np

    s = simulate(tmp_path, "--n", "7", "--steps", "600", "--seed", "1", "--behaviour",
                 "flocking")
    assert s["behaviour"] == "flocking" and s["min_separation_m"] >= 0.5
    with open(tmp_path / "poses.csv") as f:
        rows = list(csv.DictReader(f))

    def spread(step: str) -> float:
        p = np.array([[float(r["x"]), float(r["y"])] for r in rows
                      if r["step"] == step and r["id"] != "0"])
        return float(np.max(np.hypot(*(p - p.mean(axis=0)).T)))

    assert spread("599") < 0.3 * spread("0")  # the followers gather (11.8 m -> 1.3 m)


def test_the_route_of_a_run_spec_reaches_the_robots() -> None:
    from agents.config import robot_config
    from agents.route import route_length, uturn_route

    assert robot_config(spec_for(5, 10, 1, "uturn")).route == uturn_route()
    assert robot_config(spec_for(5, 10, 1, "uturn", tuning="fixed")).tuning == "fixed"
    assert route_length(robot_config(spec_for(5, 10, 1, "long")).route) == 100.0
