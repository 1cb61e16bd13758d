"""The pure half of the recording (world/recframe.py): frames, change-only rows, event levels."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from world.recframe import (
    LEADER,
    LEFT,
    SILENT,
    STRAY,
    MessageLog,
    changes,
    end_level,
    end_lines,
    gaps,
    tick_frame,
)


def row(i: int, leader: int, side: int, target: int) -> list[float]:
    return [i, leader, side, target, 0.1, 0.0, *[1.0] * 9, 0.5, 0.6, 0]


def test_a_follower_with_no_target_is_a_stray_whatever_its_side() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [3, 3, 0]])
    rows = np.array([row(0, 1, 0, -1), row(1, 0, 1, 0), row(2, 0, 1, -1)])
    f = tick_frame(0, poses, rows, [[], [], [], []], 1.0, (3, 0, 0))
    assert f.role.tolist() == [LEADER, LEFT, STRAY, SILENT]
    assert f.untracked == 1 and math.isnan(f.error[2, 0])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0.0, 1.0, 2.5, math.nan]), min_size=1, max_size=60),
       st.lists(st.integers(1, 20), min_size=1, max_size=6))
def test_changes_hold_forward_to_every_row(values: list[float], cuts: list[int]) -> None:
    """Logged in batches of any size, the rows kept, held forward, are every row."""
    v = np.array(values)[:, None] * np.array([[1.0, -1.0]])
    kept_t, kept_v, prev, start = [], [], None, 0
    for size in [*cuts, len(v)]:
        batch = v[start:start + size]
        if len(batch) == 0:
            break
        keep = changes(batch, prev)
        kept_t += (start + np.flatnonzero(keep)).tolist()
        kept_v += batch[keep].tolist()
        prev, start = batch[-1], start + len(batch)
    t = np.array(kept_t)
    held = np.array(kept_v)[np.searchsorted(t, np.arange(len(v)), side="right") - 1]
    assert np.array_equal(held, v, equal_nan=True)
    assert t[0] == 0 and t[-1] == len(v) - 1


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([1.0, 2.5, -3.0, math.nan]), min_size=1, max_size=60),
       st.lists(st.integers(1, 20), max_size=8))
def test_gaps_hold_forward_to_every_row(values: list[float], cuts: list[int]) -> None:
    """A series with NaN gaps logged in batches of any size: every number is kept, a gap by
    its first row only, and held forward the rows kept are every row."""
    v = np.array(values)[:, None] * np.array([[1.0, -1.0]])
    kept_t, kept_v, gap, start = [], [], False, 0
    for size in [*cuts, len(v)]:
        batch = v[start:start + size]
        if len(batch) == 0:
            break
        keep = gaps(batch, gap)
        kept_t += (start + np.flatnonzero(keep)).tolist()
        kept_v += batch[keep].tolist()
        gap, start = bool(np.isnan(batch[-1]).all()), start + len(batch)
    t = np.array(kept_t)
    held = np.array(kept_v)[np.searchsorted(t, np.arange(len(v)), side="right") - 1]
    assert np.array_equal(held, v, equal_nan=True)
    assert t[0] == 0 and len(t) == len(v) - sum(
        1 for k in range(1, len(v)) if math.isnan(values[k]) and math.isnan(values[k - 1]))


def test_gaps_keep_numbers_and_the_first_row_of_each_gap() -> None:
    nan = math.nan
    v = np.array([[1.0], [nan], [nan], [nan], [2.0], [nan]])
    assert np.flatnonzero(gaps(v)).tolist() == [0, 1, 4, 5]
    assert np.flatnonzero(gaps(v[1:], prev_gap=False)).tolist() == [0, 3, 4]
    assert np.flatnonzero(gaps(v[2:], prev_gap=True)).tolist() == [2, 3]


def test_changes_keep_the_ends_of_each_run() -> None:
    v = np.array([[1.0]] * 5 + [[2.0]] * 5)
    assert np.flatnonzero(changes(v, None)).tolist() == [0, 4, 5, 9]
    assert np.flatnonzero(changes(v, np.array([1.0]))).tolist() == [4, 5, 9]


def test_a_v_that_did_not_form_is_a_warning_naming_the_robots() -> None:
    s = {"valid_v": False, "v_problems": ["robot 6 follows nobody", "robot 8 follows nobody",
                                          "two robots follow robot 3"],
         "unexpected_exits": [], "messages": {"late": 0, "invalid": 2,
                                              "invalid_reasons": {"bad id": 2}}}
    lines = end_lines(s)
    assert ("V not formed: 2 robots left out (follow nobody): 6, 8", "WARN") in lines
    assert ("V not formed: two robots follow robot 3", "WARN") in lines
    assert any(t.startswith("messages over the run: invalid 2") and lvl == "WARN"
               for t, lvl in lines)
    assert end_level(s) == "WARN"
    assert end_level({"valid_v": True}) == "INFO"
    assert end_level({"valid_v": True, "unexpected_exits": ["robot 3 (pid 1) ended"]}) \
        == "ERROR"
    assert ("unexpected exit: robot 3 (pid 1) ended", "ERROR") in \
        end_lines({"unexpected_exits": ["robot 3 (pid 1) ended"]})


def test_late_outboxes_are_warned_about_once_in_a_while() -> None:
    poses = np.zeros((3, 3))
    log = MessageLog()
    out = []
    for k in range(250):
        rows = np.array([row(0, 1, 0, -1), row(1, 0, 1, 0)])  # robot 2 silent
        late = 1 if k % 10 == 0 else 0
        line = log.update(tick_frame(k, poses, rows, [[], [], []], 1.0, (2, late, 0)))
        if line is not None:
            out.append(line)
    assert [s for _, _, s in out] == [0, 100, 200]
    assert out[0] == ("messages: 1 late outboxes; no outbox this tick from robots 2", "WARN",
                      0)
    assert out[1][0].startswith("messages: 10 late outboxes since step 0")
