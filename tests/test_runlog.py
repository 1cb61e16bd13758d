"""world.runlog: whole CSV rows per tick, salvage of a killed run, the V judged over the
robots still answering, flocking runs scored as flocks (pure: no processes, no network)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from world.metrics import GONE_TICKS, judged_robots, v_problems
from world.runlog import RunLog, salvage

L_D = 2.0


def out(i: int, target: int, side: int, role: str = "follower") -> dict[str, Any]:
    """The decoded outbox fields RunLog reads."""
    return {"id": i, "tick": 0, "cmd": [0.5, 0.0],
            "bc": {"role": role, "target": target, "side": side},
            "tel": {"gains": None, "fbest": None, "fmean": None}}


def v_poses() -> np.ndarray:
    """Leader 0 at the origin heading +x; 1 and 2 behind it on the left, 3 on the right."""
    return np.array([[0.0, 0.0, 0.0], [-1.4, 1.4, 0.0], [-2.8, 2.8, 0.0], [-1.4, -1.4, 0.0]])


def v_outs(ids: set[int]) -> dict[int, dict[str, Any]]:
    every = {0: out(0, -1, 0, "leader"), 1: out(1, 0, 1), 2: out(2, 1, 1), 3: out(3, 0, -1)}
    return {i: o for i, o in every.items() if i in ids}


def test_judged_robots_drops_the_silent_keeps_the_leader() -> None:
    heard = {0: 50, 1: 50, 2: 50 - GONE_TICKS, 3: 45}
    assert judged_robots(heard, 50, None, 0) == {0, 1, 3}
    assert judged_robots(heard, 50, {1, 2}, 0) == {0, 1}
    assert judged_robots({}, -1, None, 4) == {4}


def test_v_problems_over_the_alive_ignore_a_dead_claimant() -> None:
    """Robot 3 (dead) still 'holds' the slot behind 0 on the right that 4 took over."""
    targets, sides = {1: 0, 3: 0, 4: 0}, {1: 1, 3: -1, 4: -1}
    assert any("two followers" in p for p in v_problems(0, targets, sides))
    assert v_problems(0, targets, sides, {0, 1, 4}) == []


def test_killed_follower_left_out_of_valid_v_as_of_untracked() -> None:
    """A follower that stops answering (SIGKILL from outside, no planned fault: alive None)
    is neither untracked nor part of the V at the end; while it answers, it counts."""
    log = RunLog(None, 4, 0, L_D, behaviour="formation")
    for k in range(5):
        log.record(k, v_poses(), v_outs({0, 1, 2, 3}))
    log.targets[3] = None  # its last word: it followed nobody (then it was killed)
    s = log.summary({"behaviour": "formation"}, v_poses(), {})
    assert s["final_untracked"] == 0 and not s["valid_v"]  # it still answers: it counts
    for k in range(5, 5 + GONE_TICKS):
        log.record(k, v_poses(), v_outs({0, 1, 2}))
    s = log.summary({"behaviour": "formation"}, v_poses(), {})
    assert s["final_untracked"] == 0 and s["valid_v"], s["v_problems"]


def read_lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines(keepends=True)


def test_csvs_hold_whole_rows_after_every_tick(tmp_path: Path) -> None:
    """Each tick is on disk (unbuffered) once `record` returns: whole lines only."""
    log = RunLog(tmp_path, 4, 0, L_D)
    for k in range(3):
        log.record(k, v_poses(), v_outs({0, 1, 2, 3}))
        for name, per_tick in (("swarm.csv", 1), ("poses.csv", 4), ("robots.csv", 3)):
            lines = read_lines(tmp_path / name)
            assert len(lines) == 1 + per_tick * (k + 1) and lines[-1].endswith(b"\r\n")
    log.close_series(v_poses())


def test_salvage_trims_cut_rows_and_scores_the_whole_ones(tmp_path: Path) -> None:
    log = RunLog(tmp_path, 4, 0, L_D)
    for k in range(4):
        log.record(k, v_poses(), v_outs({0, 1, 2, 3}))
    want = log.summary({"behaviour": "formation"}, v_poses(), {})
    for name in ("swarm.csv", "poses.csv"):  # the world dies writing tick 4
        with open(tmp_path / name, "ab") as f:
            f.write(b"4,0.12")
    s = salvage(tmp_path)
    assert s["steps"] == 4 and s["last_step"] == 3 and s["salvaged"]
    assert s["trimmed_bytes"] == {"robots.csv": 0, "swarm.csv": 6, "poses.csv": 6}
    assert all(read_lines(tmp_path / n)[-1].endswith(b"\r\n") for n in ("swarm.csv", "poses.csv"))
    assert math.isclose(s["mean_error_m"], want["mean_error_m"], rel_tol=1e-5, abs_tol=1e-9)
    assert s["convergence_step"] == want["convergence_step"] == 0
    assert s["last_untracked"] == 0
    assert math.isclose(s["min_separation_m"], log.min_sep, rel_tol=1e-5)
    assert salvage(tmp_path)["trimmed_bytes"]["swarm.csv"] == 0  # idempotent


def test_salvage_of_a_run_that_never_wrote(tmp_path: Path) -> None:
    (tmp_path / "swarm.csv").write_bytes(b"step,mean")  # a cut header
    assert salvage(tmp_path)["steps"] == 0
    assert salvage(tmp_path / "nothing")["steps"] == 0


def test_flocking_summary_has_flock_scores_and_no_v_failures() -> None:
    log = RunLog(None, 4, 0, L_D)
    poses = v_poses()
    flock = {0: out(0, -1, 0, "leader"), **{i: out(i, -1, 0) for i in (1, 2, 3)}}
    for k in range(3):
        log.record(k, poses, flock)
    s = log.summary({"behaviour": "flocking"}, poses, {})
    assert s["valid_v"] is None and s["v_problems"] == [] and s["final_untracked"] is None
    assert s["mean_error_m"] is None and s["convergence_step"] is None
    f = s["flocking"]
    assert f["order_parameter_final"] == 1.0 and f["groups_final"] == f["groups_max"] == 1
    assert f["fragmented_steps"] == 0 and f["min_separation_m"] == s["min_separation_m"]
    # centroid (-1.4, 0.7): robot 2 at (-2.8, 2.8) is the farthest
    assert math.isclose(f["cohesion_radius_m_final"], math.hypot(1.4, 2.1))
    assert f["sensing_range_m"] == 10.0


def test_formation_summary_has_no_flocking_key() -> None:
    log = RunLog(None, 4, 0, L_D)
    log.record(0, v_poses(), v_outs({0, 1, 2, 3}))
    s = log.summary({"behaviour": "formation"}, v_poses(), {})
    assert "flocking" not in s and s["valid_v"] is True and s["final_untracked"] == 0


CHILD = """
import sys
from pathlib import Path
import numpy as np
sys.path.insert(0, {tests!r})
from test_runlog import v_outs, v_poses
from world.runlog import RunLog
log = RunLog(Path({out!r}), 4, 0, 2.0)
k = 0
while True:
    log.record(k, v_poses() + np.array([k * 1e-3, 0.0, 0.0]), v_outs({{0, 1, 2, 3}}))
    k += 1
"""


def test_sigkilled_writer_leaves_whole_rows(tmp_path: Path) -> None:
    """A process killed mid-run (SIGKILL: no flush, no close) leaves whole rows only."""
    import signal
    import subprocess
    import sys

    from bus import wait_until

    tests = str(Path(__file__).resolve().parent)
    p = subprocess.Popen([sys.executable, "-c", CHILD.format(tests=tests, out=str(tmp_path))],
                         cwd=Path(tests).parent)
    try:
        wait_until(lambda: (tmp_path / "swarm.csv").exists()
                   and (tmp_path / "swarm.csv").read_bytes().count(b"\n") > 200, 60,
                   "200 ticks on disk")
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    s = salvage(tmp_path)
    assert s["steps"] > 200 and s["last_step"] == s["steps"] - 1
    assert s["trimmed_bytes"] == {"robots.csv": 0, "swarm.csv": 0, "poses.csv": 0}
    # a tick is written robots, swarm, poses: a kill between files leaves them a tick apart
    poses, robots = read_lines(tmp_path / "poses.csv"), read_lines(tmp_path / "robots.csv")
    assert (len(poses) - 1) % 4 == 0 and (len(poses) - 1) // 4 in (s["steps"] - 1, s["steps"])
    assert (len(robots) - 1) % 3 == 0 and (len(robots) - 1) // 3 in (s["steps"], s["steps"] + 1)
