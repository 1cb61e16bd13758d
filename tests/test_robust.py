"""`--control robust` (docs/robust.md): its pieces on their own, and the whole in both
engines. The paper's method is untouched by it (tests/test_golden.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from agents.config import robot_config
from agents.robot import DEFAULT_FIXED_GAINS, ROBUST_GAIN_BAND, Robot
from agents.tuner import TrackState, TunerConfig, rollout_cost
from launcher import robustness
from launcher.engine import run_inprocess
from model.faultplan import FaultPlan, Noise
from model.spec import ROBUST_ERROR_FILTER, SpecError, spec_for

ST = TrackState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.25, 0.0, (0.25, 0.0), 0.0)
CALM = np.array([DEFAULT_FIXED_GAINS])
JUMPY = np.array([(2.5, 0.39, 0.03, 4.8, 0.15, 2.6, 1.0, 0.2, 2.6)])  # large kd: BSO's pick


def _noisy(gains: np.ndarray, sd: float, draws: int = 40) -> float:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(draws):
        n = rng.standard_normal((22, 3))
        n[:, :2] *= sd
        n[:, 2] = 0.0
        out.append(rollout_cost(gains, ST, 0.1, 0.5, 2.0, 20, 0.1, None, 0.5, n)[0])
    return float(np.mean(out))


def test_noisy_rollout_scores_noise_amplification() -> None:
    """Without noise the two gain sets track a steady slot equally (cost ~0); with 2 cm of
    measurement noise the set with large derivative gains scores more than twice worse."""
    assert rollout_cost(CALM, ST, 0.1, 0.5, 2.0, 20, 0.1)[0] < 1e-12
    assert rollout_cost(JUMPY, ST, 0.1, 0.5, 2.0, 20, 0.1)[0] < 1e-12
    assert _noisy(JUMPY, 0.02) > 2.0 * _noisy(CALM, 0.02)
    zero = np.zeros((22, 3))  # no noise drawn: exactly the paper's rollout
    assert rollout_cost(JUMPY, ST, 0.1, 0.5, 2.0, 20, 0.1, None, 0.5, zero)[0] == \
        rollout_cost(JUMPY, ST, 0.1, 0.5, 2.0, 20, 0.1, None, 0.5)[0]


def test_robust_config_bounds_and_defaults() -> None:
    spec = spec_for(5, 10, 1, mode="robust")
    assert spec.control.error_filter == ROBUST_ERROR_FILTER  # the filter is on by default
    cfg = robot_config(spec)
    assert cfg.robust and cfg.tuner.noise_weight > 0
    lo, hi = np.array(cfg.tuner.bounds.lower), np.array(cfg.tuner.bounds.upper)
    g = np.array(DEFAULT_FIXED_GAINS)
    assert np.all(lo <= g) and np.all(g <= hi) and np.all(lo < hi)
    assert np.allclose(lo[g > 0], ROBUST_GAIN_BAND[0] * g[g > 0])
    paper = robot_config(spec_for(5, 10, 1))
    assert not paper.robust and paper.tuner == TunerConfig()  # the paper's tuner, untouched
    assert spec_for(5, 10, 1, mode="robust", error_filter=1.0).control.error_filter == 1.0
    with pytest.raises(SpecError, match="control.mode"):
        spec_for(5, 10, 1, mode="careful")


def test_robust_differs_from_paper_and_is_seeded() -> None:
    plan = FaultPlan((Noise(0, 0.05, 0.02),))
    a = run_inprocess(spec_for(5, 150, 3, faults=plan, mode="robust"), None)
    b = run_inprocess(spec_for(5, 150, 3, faults=plan, mode="robust"), None)
    p = run_inprocess(spec_for(5, 150, 3, faults=plan, error_filter=ROBUST_ERROR_FILTER), None)
    assert a["final_poses"] == b["final_poses"] and a["control"] == "robust"
    assert a["final_poses"] != p["final_poses"]


def test_robust_range_noise_estimate() -> None:
    """Second differences of a neighbour's range recover the range noise's spread, and
    those of its bearing (in the compass frame, while I turn) the bearing noise's."""
    r = Robot(1, robot_config(spec_for(3, 10, 1, mode="robust")), 1, leader=False)
    rng = np.random.default_rng(5)
    from agents.formation import Seen

    for k in range(2000):
        heading = 0.05 * k  # I turn; the neighbour's compass bearing drifts slowly
        brg = 0.1 + 0.0005 * k - heading + 0.015 * rng.standard_normal()
        r._track_ranges([Seen(2, 3.0 + 0.001 * k + 0.04 * rng.standard_normal(), brg, None)],
                        k, heading)
    assert 0.03 < np.sqrt(r.range_var) < 0.05
    assert 0.011 < np.sqrt(r.bearing_var) < 0.019


def test_spawn_robust_equals_simulate(tmp_path: Path) -> None:
    scen = tmp_path / "noise.toml"
    scen.write_text('[[fault]]\nkind = "noise"\nstep = 0\nrange_m = 0.05\nbearing_rad = 0.02\n')
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--out",
                        str(tmp_path / "d"), "--quiet", "--no-record", "--n", "5", "--steps",
                        "200", "--seed", "2", "--control", "robust", "--scenario", str(scen)],
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    ref = run_inprocess(spec_for(5, 200, 2, mode="robust",
                                 faults=FaultPlan((Noise(0, 0.05, 0.02),))), None)
    assert s["control"] == "robust"
    assert max(abs(x - y) for k in s["final_poses"]
               for x, y in zip(s["final_poses"][k], ref["final_poses"][k], strict=True)) <= 1e-9


def test_robustness_experiment_small(tmp_path: Path) -> None:
    """The experiment end to end on a tiny grid: rows, table, markdown and figure."""
    runs = robustness.plan(("clean", "noise-5cm"), ("paper", "robust"), (5,), 1, 120)
    rows = [robustness.run_one(r) for r in runs]
    table = robustness.write(tmp_path, rows, "test")
    assert len(rows) == 4 and len(table) == 4
    assert (tmp_path / "robustness.png").stat().st_size > 1000
    assert "| noise-5cm | 5 | robust |" in (tmp_path / "robustness.md").read_text()
    with pytest.raises(ValueError, match="unknown case"):
        robustness.plan(("nope",), ("paper",), (5,), 1)


def test_robustness_experiment_resumes_from_its_saved_rows(tmp_path: Path) -> None:
    """Each row is saved as its run ends; a stopped experiment run again keeps the saved
    rows (not re-run: the marked one comes back as saved) and runs only the rest, a line
    cut short by the interrupt ignored."""
    import json

    runs = robustness.plan(("clean",), ("robust",), (3,), 2, 30)
    partial = tmp_path / robustness.PARTIAL
    first = robustness.run_one(runs[0])
    partial.write_text(json.dumps({**first, "marked": True}) + "\n" + '{"case": "cle')
    calls: list[int] = []
    rows = robustness.run_all(runs, 1, lambda k, n: calls.append(k), partial)
    assert rows[0]["marked"] and "marked" not in rows[1] and rows[1]["seed"] == 2
    assert calls[-1] == 2
    saved = robustness.done_rows(partial)
    assert len(saved) == 2 and saved[robustness.run_key(runs[1])] == rows[1]


def test_cli_control_flag(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "simulate", "--n", "3",
                        "--steps", "5", "--control", "sturdy"], capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "--control" in p.stderr


def test_free_bearing_points_out_of_a_wedge() -> None:
    from agents.avoidance import free_bearing

    # two bodies ahead-left and ahead-right: the way out is back the way I came
    assert abs(abs(free_bearing([(0.55, 0.5), (0.55, -0.5)], 0.0)) - np.pi) < 1e-9
    # bodies ahead and left: out to the right-back quadrant
    b = free_bearing([(0.55, 0.0), (0.55, np.pi / 2)], 0.0)
    assert b < -np.pi / 4 or b > 3 * np.pi / 4  # away from both
    assert free_bearing([], 0.3) == pytest.approx(np.pi / 12)  # nothing near: the goal's way


def test_unstick_escapes_after_a_stall_then_hands_back() -> None:
    from agents.robot import ESCAPE_TICKS, STALL_TICKS

    r = Robot(1, robot_config(spec_for(3, 10, 1, mode="robust")), 1, leader=False)
    wedge = [(0.56, 0.5), (0.56, -0.5)]
    heading = 0.0
    for _ in range(STALL_TICKS - 1):  # held, but not yet for long enough
        assert r._unstick(0.3, 0.0, 0.5, wedge, heading, 0.0) == (0.0, 0.5)
    r._unstick(0.3, 0.0, 0.5, wedge, heading, 0.0)
    assert r.escape_ticks == ESCAPE_TICKS and "stalled" in r.events[-1]
    v, w = r._unstick(0.3, 0.0, 0.5, wedge, heading, 0.0)
    assert v == 0.0 and abs(w) == r.cfg.w_max_rps  # turns round first
    v, w = r._unstick(0.3, 0.0, 0.0, wedge, heading + np.pi, 0.0)  # now facing out
    assert v > 0.0 and abs(w) < 1e-6
    for _ in range(ESCAPE_TICKS):
        r._unstick(0.3, 0.0, 0.0, wedge, heading + np.pi, 0.0)
    assert r.escape_ticks == 0
    assert r._unstick(0.3, 0.25, 0.1, [], 0.0, 0.0) == (0.25, 0.1)  # free again: its own way


def test_sensing_cases_plans() -> None:
    """The sensing and restart cases make the fault plans they name, and each fits a run of
    N = 11 and 21 (FaultPlan.check: a restart after its crash, ids in range)."""
    from model.faultplan import Actuation, Bias, Crash, Dropout, Restart

    def faults(case: str, n: int = 11, steps: int = 1000) -> tuple:  # type: ignore[type-arg]
        return robustness.CASES[case].plan(n, steps)

    assert faults("bias-2cm") == (Bias(0, 0.02, 0.008),)
    assert faults("bias-5cm") == (Bias(0, 0.05, 0.02),)
    assert faults("dropout-30") == (Dropout(0, 0.3),)
    assert faults("slip-10") == (Actuation(0, v_rel=0.1, w_rel=0.1),)
    mix = faults("sensing mix")
    assert [type(f).__name__ for f in mix] == ["Noise", "Bias", "Dropout", "Actuation"]
    assert mix[0] == Noise(0, 0.02, 0.4 * 0.02) and mix[3] == Actuation(0, v_rel=0.05,
                                                                      w_rel=0.05)
    # N = 11, 1000 steps: scenarios/restart-during-election.toml exactly
    assert faults("restart in election") == (Crash(250, (5,)), Crash(400, "leader"),
                                             Restart(415, (5,)))
    assert faults("restart in election", 21, 1500) == (Crash(375, (5,)), Crash(600, "leader"),
                                                       Restart(615, (5,)))
    for case in robustness.SENSING_CASES:
        assert case in robustness.DEFAULT_CASES
        for r in robustness.plan((case,), ("paper",), (5, 11, 21), 1):
            FaultPlan(robustness.CASES[case].plan(r.n, r.steps)).check(r.n, r.steps)


def test_sensing_mix_short_run_counts_every_fault() -> None:
    """One short run of the mix: every body fault acted (lost detections, biased ones,
    slipped commands), and its row is complete."""
    (r,) = robustness.plan(("sensing mix",), ("robust",), (5,), 1, 60)
    case = robustness.CASES[r.case]
    spec = spec_for(5, 60, 1, case.route, faults=FaultPlan(case.plan(5, 60)), mode="robust")
    with tempfile.TemporaryDirectory() as tmp:
        s = run_inprocess(spec, Path(tmp))
    body = s["body_faults"]
    assert body["detections_lost"] > 0 and body["detections_biased"] > 0
    assert body["commands_slipped"] > 0
    row = robustness.run_one(r)
    assert row["case"] == "sensing mix" and row["steps"] == 60 and not row["converged"]
    assert row["min_separation_m"] > 0.0


def test_robustness_merge_replaces_and_appends(tmp_path: Path) -> None:
    """--merge: the rows of a second call join the first's in DIR (a run made again is
    replaced), the table covers both, and both commands are named."""
    def row(ctl: str, seed: int, err: float | None) -> dict:  # type: ignore[type-arg]
        return {"case": "clean", "controller": ctl, "n": 5, "seed": seed, "steps": 100,
                "converged": err is not None, "convergence_s": None if err is None else 5.0,
                "error_after_m": err, "tail_error_m": err or 0.3, "min_separation_m": 0.6,
                "valid_v": True, "problems": ""}

    robustness.write(tmp_path, [row("paper", 1, 0.01), row("paper", 2, None)], "first")
    table = robustness.write(tmp_path, [row("robust", 1, 0.02), row("paper", 2, 0.03)],
                             "second", merge=True)
    back = robustness.load_rows(tmp_path)
    assert [(r["controller"], r["seed"], r["error_after_m"]) for r in back] == [
        ("paper", 1, 0.01), ("paper", 2, 0.03), ("robust", 1, 0.02)]
    assert [(t["controller"], t["converged"]) for t in table] == [("paper", 2), ("robust", 1)]
    md = (tmp_path / "robustness.md").read_text()
    assert md.startswith("Made by `first`, then `second`.")
    robustness.write(tmp_path, [row("robust", 1, 0.02)], "alone")  # no merge: replaced
    assert len(robustness.load_rows(tmp_path)) == 1

def test_detour_goes_round_a_wall_of_bodies() -> None:
    from agents.avoidance import DETOUR_CLEAR_M, detour

    wall = [(1.0, 0.45), (1.0, -0.45)]  # two bodies ~0.87 m apart, straight ahead: no gap
    brg, side = detour(wall, 0.0, 3.0)
    assert abs(brg) > 0.45 + np.arcsin(DETOUR_CLEAR_M)  # outside the wall's edge
    assert detour(wall, 0.0, 3.0, prefer=-side)[1] == -side  # the side taken last tick stays
    assert detour(wall, 0.0, 0.1) is None  # the goal lies before the wall
    assert detour([(1.0, 1.4)], 0.0, 3.0) is None  # a body off to the side: the way is free
    assert detour([(3.0, 0.15), (3.0, -0.15)], 0.0, 5.0) is not None  # a wall farther off
    # far apart (a gap a robot fits through, 2.4 m): only the body on the way is gone round
    brg, _ = detour([(2.0, 0.05), (2.0, -0.6)], 0.0, 4.0)
    assert abs(brg - 0.05) > np.arcsin(DETOUR_CLEAR_M / 2.0)  # round it ...
    assert brg > -0.6  # ... through the gap, not round both as one wall


def _robust(rid: int, leader: bool, route: str = "straight") -> Robot:
    return Robot(rid, robot_config(spec_for(3, 10, 1, route=route, mode="robust")), 1,
                 leader=leader)


def test_follower_detours_instead_of_driving_into_a_gap_between_bodies() -> None:
    from agents.formation import Seen
    from agents.robot import BODY_SILENT_TICKS

    r = _robust(2, leader=False)
    bodies = [Seen(5, 0.6, 0.7, None), Seen(6, 0.6, -0.7, None)]
    for k in range(BODY_SILENT_TICKS + 1):
        r.bodies = r._find_bodies(bodies, k)
    assert [s.id for s in r.bodies] == [5, 6]
    r.goal_bearing, r.goal_dist = 0.0, 2.0  # my slot lies straight through the gap
    v, w = r._detour(0.3, 0.0)
    assert abs(w) > 0.0 and v < 0.3 and r.detour_side != 0 and abs(r.goal_bearing) > 0.7
    side = r.detour_side
    r.goal_bearing = -0.1 * side  # my controller would now turn the other way, on the spot
    v2, w2 = r._detour(0.0, -2.0 * side)
    assert r.detour_side == side and w2 * w > 0.0  # the detour keeps the command and its side
    r.bodies = []
    assert r._detour(0.3, 0.1) == (0.3, 0.1) and r.detour_side == 0


def test_leader_moves_its_v_off_a_body_once_the_route_is_over() -> None:
    from agents.formation import Seen
    from agents.robot import BODY_SILENT_TICKS, CLEAR_MPS

    r = _robust(0, leader=True)
    # a body 0.1 m from my first right slot (1 m behind-right at 45 deg; heading 0)
    on_slot = Seen(7, 1.0, -3 * np.pi / 4 + 0.1, None)
    live = Seen(8, 3.0, np.pi, {"role": "follower"})
    for k in range(BODY_SILENT_TICKS - 1):  # not yet silent for long enough: stays
        r.bodies = r._find_bodies([on_slot, live], k)
        assert r._clear_v(0.0, 0.0, [on_slot, live], 0.0) == (0.0, 0.0)
    r.bodies = r._find_bodies([on_slot, live], BODY_SILENT_TICKS)
    assert r._clear_v(0.0, 0.0, [on_slot, live], 0.0) == (CLEAR_MPS, 0.0)
    assert "moving the V off the body of robot 7" in r.events
    away = Seen(7, 1.6, np.pi / 2, None)  # beside me, on no slot: the V stays
    r.bodies = r._find_bodies([away], BODY_SILENT_TICKS + 1)
    assert r._clear_v(0.0, 0.0, [away], 0.0) == (0.0, 0.0)


def test_circling_back_aims_at_a_point_no_robot_keeps_out() -> None:
    from agents.avoidance import DETOUR_CLEAR_M
    from agents.formation import Seen
    from agents.robot import REAPPROACH_BACK_M

    r = _robust(2, leader=False)
    e = (2.0, 0.0, 0.0)  # my slot 2 m ahead, its heading mine
    assert r._clear_back(e) == REAPPROACH_BACK_M  # nobody near: the usual point
    # a robot 0.9 m ahead (a body, or a live one: my follower on its slot, robots waiting
    # at the join point), 0.3 m short of the usual point: a point nearer the slot instead,
    # the farthest back that keeps clear of it
    r.near = [Seen(7, 0.9, 0.0, None)]
    back = r._clear_back(e)
    assert back == 0.35 and (2.0 - back) - 0.9 >= DETOUR_CLEAR_M
    r.target = 7  # my target is never in the way (my slot is behind it)
    assert r._clear_back(e) == REAPPROACH_BACK_M
