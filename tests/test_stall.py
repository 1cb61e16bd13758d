"""world.stallmetrics through world.runlog: valid_v is false when a follower is not at its
slot or follows a robot that is not running, and stalled robots are named (pure: synthetic
poses and outboxes, no processes)."""

from __future__ import annotations

from typing import Any

import numpy as np
from test_runlog import L_D, v_outs, v_poses

from world.runlog import RunLog
from world.stallmetrics import AT_SLOT_M, STALL_WINDOW_TICKS, StallWatch, stall_report


def run_log(ticks: int, poses_at: Any, outs_at: Any, alive: set[int] | None = None,
            ) -> dict[str, Any]:
    log = RunLog(None, 4, 0, L_D, "formation")
    for k in range(ticks):
        log.record(k, poses_at(k), outs_at(k))
    p = poses_at(ticks - 1)
    log.close_series(p)
    return log.summary({"behaviour": "formation"}, p, {}, alive)


def test_a_v_at_its_slots_is_valid_and_nobody_stalls() -> None:
    s = run_log(80, lambda k: v_poses(), lambda k: v_outs({0, 1, 2, 3}))
    assert s["valid_v"] and s["slot_problems"] == [] and s["stalled"]["ids"] == []
    assert set(s["slots"]["errors_m"]) == {"1", "2", "3"}
    assert max(s["slots"]["errors_m"].values()) < 0.05


def test_a_wedged_follower_makes_the_v_invalid_and_is_stalled() -> None:
    """Robot 2 stands 0.8 m off its slot, its turn rate flipping every tick (the issue's
    follower wedged between two bodies): the follow graph is a V, but valid_v is false."""
    def poses(k: int) -> np.ndarray:
        p = v_poses()
        p[2, :2] += (0.8, 0.0)
        return p

    def outs(k: int) -> dict[int, dict[str, Any]]:
        o = v_outs({0, 1, 2, 3})
        o[2] = {**o[2], "cmd": [0.0, 0.6 if k % 2 else -0.6]}
        return o

    s = run_log(80, poses, outs)
    assert s["v_problems"] == [] and not s["valid_v"]
    assert s["slot_problems"] == ["robot 2 is 0.81 m from its slot"]
    assert s["stalled"]["ids"] == [2]
    r = s["stalled"]["robots"]["2"]
    assert r["still"] and r["flipping"] and r["moved_m"] == 0.0 and r["flip_share"] == 1.0


def test_a_follower_closing_in_is_not_stalled_nor_off_slot_within_tolerance() -> None:
    """0.2 m off (< one robot diameter) and moving: at its slot by the summary's rule;
    moving 0.5 m over the window: not still."""
    def poses(k: int) -> np.ndarray:
        p = v_poses()
        p[3, 0] += 0.2 + 0.01 * (80 - k)
        return p

    s = run_log(80, poses, lambda k: v_outs({0, 1, 2, 3}))
    assert s["valid_v"] and s["stalled"]["ids"] == []
    assert AT_SLOT_M == 0.3 and 0.19 < s["slots"]["errors_m"]["3"] < 0.25


def test_following_a_crashed_robot_is_not_a_v() -> None:
    """Robot 1 crashed at tick 40 (not in `alive`); robot 2 still follows its body."""
    s = run_log(80, lambda k: v_poses(), lambda k: v_outs({0, 2, 3} if k >= 40 else
                                                         {0, 1, 2, 3}), alive={0, 2, 3})
    assert s["v_problems"] == []  # the follow graph alone does not see it
    assert s["slot_problems"] == ["robot 2 follows robot 1, which is not running"]
    assert not s["valid_v"]


def test_a_still_follower_that_follows_nobody_is_stalled() -> None:
    def outs(k: int) -> dict[int, dict[str, Any]]:
        o = v_outs({0, 1, 2, 3})
        o[3] = {**o[3], "bc": {**o[3]["bc"], "target": -1, "side": 0}}
        return o

    s = run_log(80, lambda k: v_poses(), outs)
    assert s["v_problems"] == ["robot 3 follows nobody"] and "3" not in s["slots"]["errors_m"]
    assert s["stalled"]["ids"] == [3] and s["stalled"]["robots"]["3"]["still"]


def test_stall_window_and_leader_rules() -> None:
    """Only robots served the whole window are judged; a still leader is never stalled
    (it has no slot), a flipping one is."""
    w = StallWatch()
    poses = v_poses()
    for k in range(STALL_WINDOW_TICKS):
        o = v_outs({0, 1, 2, 3} if k > 0 else {0, 1, 2})
        o[0] = {**o[0], "cmd": [0.0, 0.5 if k % 2 else -0.5]}
        w.record(poses, o)
    rep = stall_report(w, {0, 1, 2, 3}, 0, off_slot={1, 3})
    assert rep["ids"] == [0, 1]  # 3 missed a tick of the window; 2 is at its slot
    assert rep["robots"]["0"] == {"still": False, "flipping": True, "moved_m": 0.0,
                                  "flip_share": 1.0}
    short = StallWatch()
    short.record(poses, v_outs({0, 1}))
    assert stall_report(short, {0, 1}, 0, {1})["ids"] == []


def test_report_lines_name_the_stalled() -> None:
    from launcher.report import summary_lines

    s = {"mean_error_m": 0.01, "convergence_step": 5, "min_separation_m": 0.6, "valid_v": False,
         "v_problems": [], "slot_problems": ["robot 2 is 0.80 m from its slot"],
         "stalled": {"window_s": 5.0, "robots": {"2": {"still": True, "flipping": True}}}}
    lines = summary_lines(s)
    assert "not a valid V: robot 2 is 0.80 m from its slot" in lines
    assert "stalled over the last 5 s: robot 2 (still off its slot, heading flipping)" in lines
    assert not any("stalled" in x for x in summary_lines({**s, "stalled": {"robots": {}}}))
