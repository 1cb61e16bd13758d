"""launcher.report: the end-of-run lines of both kinds of summary; never None or "-"."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from launcher.report import fmt_m, summary_lines

GOLDEN = Path(__file__).resolve().parent / "golden"


def golden(name: str) -> dict[str, Any]:
    s: dict[str, Any] = json.loads((GOLDEN / f"{name}.json").read_text())
    return {**s, "timing": {"steps_per_s": 190.0, "wall_s": 3.0}}


def no_placeholders(lines: list[str]) -> None:
    text = "\n".join(lines)
    assert "None" not in text and " - " not in text and "nan" not in text.lower(), text


def test_fmt_m() -> None:
    assert fmt_m(0.10094) == "0.101 m" and fmt_m(1e-12) == "< 1e-06 m"
    assert fmt_m(0.0001234) == "0.000123 m" and fmt_m(12.34) == "12.3 m"


def test_formation_lines() -> None:
    lines = summary_lines(golden("sim-n5"))
    no_placeholders(lines)
    assert lines[0].startswith("mean error over the last 100 steps ")
    assert lines[1].startswith("converged at step ") and lines[3] == "valid V"
    assert lines[-1] == "300 steps, 190 steps/s"


def test_formation_failures_in_words() -> None:
    s = {**golden("sim-n5"), "mean_error_m": None, "convergence_step": None,
         "min_separation_m": None, "valid_v": False,
         "v_problems": [f"robot {i} follows nobody" for i in range(1, 6)]}
    lines = summary_lines(s)
    no_placeholders(lines)
    assert "no follower tracked" in lines[0] and lines[1].startswith("did not converge")
    assert "fewer than two" in lines[2]
    assert lines[3] == ("not a valid V: robot 1 follows nobody; robot 2 follows nobody; "
                        "robot 3 follows nobody; and 2 more")


def test_tiny_error_is_not_zero() -> None:
    assert summary_lines({**golden("sim-n5"), "mean_error_m": 1e-12})[0].endswith("< 1e-06 m")


def test_flocking_lines() -> None:
    s = {**golden("sim-n9-flocking"), "valid_v": None, "v_problems": [],
         "flocking": {"sensing_range_m": 10.0, "order_parameter_final": 0.621,
                      "order_parameter_mean": 0.39, "cohesion_radius_m_final": 10.76,
                      "cohesion_radius_m_max": 17.19, "groups_final": 2, "fragmented_steps": 7}}
    lines = summary_lines(s)
    no_placeholders(lines)
    text = "\n".join(lines)
    assert "V" not in text.replace("steps/s", "") and "follow" not in text
    assert lines[0].startswith("order parameter 0.621 at the end, mean 0.39 over the run")
    assert lines[1].startswith("cohesion radius 10.8 m at the end, max 17.2 m over the run")
    assert lines[3] == ("2 groups at the end (robots within 10 m linked), "
                        "split in 7 steps of the run")


def test_warnings() -> None:
    s = {**golden("spawn-n5"), "clock": "realtime 10.0 Hz", "interrupted": True,
         "messages": {"late_ticks": 4, "missed": 6},
         "unexpected_exits": ["robot 3 (pid 77) ended with -9"]}
    w = [ln for ln in summary_lines(s) if ln.startswith("warning: ")]
    assert len(w) == 4
    assert w[0].startswith("warning: 4 of 300 ticks were late") and "10.0 Hz" in w[0]
    assert "missed 6 outbox(es) over 4 tick(s)" in w[1]
    assert w[2] == "warning: robot 3 (pid 77) ended with -9"
    assert w[3].startswith("warning: interrupted after 300 steps")
    assert not [ln for ln in summary_lines(golden("spawn-n5")) if ln.startswith("warning")]


def test_salvaged_summary() -> None:
    s = {"mode": "distributed", "n_robots": 5, "seed": 1, "salvaged": True, "steps": 42,
         "mean_error_m": 0.5, "convergence_step": None, "min_separation_m": 0.7}
    lines = summary_lines(s)
    no_placeholders(lines)
    assert lines[3].startswith("V: not judged")
    assert lines[-1] == ("warning: the world process died; scores salvaged from the CSVs "
                         "(42 whole steps)")
