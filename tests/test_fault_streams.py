"""Fault streams are keyed by the fault, not by its place in the plan: adding a fault at step
S (a leader kill, which plan_from_options puts before --drop, or one more drop or latency)
leaves a run unchanged up to S (model/faultplan.py: FaultPlan.stream_keys)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from launcher.engine import run_inprocess
from model.faultplan import DIGEST_WORDS, fault_digest
from model.spec import spec_for
from world.faults import LEADER, Arrive, Crash, Drop, FaultPlan, Latency, LinkModel

N, STEPS, SEED, S = 7, 160, 3, 90
BASE = FaultPlan((Drop(0, 0.2), Latency(0, 1, jitter=2), Arrive(20, (6,))))


def _rows(out: Path, name: str, before: int) -> list[list[str]]:
    with open(out / name, newline="") as fh:
        return [r for r in list(csv.reader(fh))[1:] if int(r[0]) <= before]


def _run(tmp_path: Path, tag: str, plan: FaultPlan) -> Path:
    out = tmp_path / tag
    run_inprocess(spec_for(N, STEPS, SEED, faults=plan), out)
    return out


@pytest.mark.parametrize("extra,first", [
    (Crash(S, LEADER), True),  # where --kill leader@S goes: before the drop
    (Drop(S, 0.3), True),
    (Latency(S, 2, jitter=3, until=S + 30), False),
])
def test_a_fault_added_at_step_s_changes_nothing_before_s(tmp_path: Path, extra: object,
                                                         first: bool) -> None:
    plan = (FaultPlan((extra,)) + BASE) if first else (BASE + FaultPlan((extra,)))  # type: ignore[arg-type]
    ref, got = _run(tmp_path, "ref", BASE), _run(tmp_path, "got", plan)
    for name in ("poses.csv", "robots.csv"):
        assert _rows(ref, name, S) == _rows(got, name, S), name
    assert _rows(ref, "poses.csv", STEPS) != _rows(got, "poses.csv", STEPS)  # it did act


def test_stream_keys_are_content_digests_with_an_occurrence() -> None:
    a, b = Drop(0, 0.2), Latency(0, 1, jitter=2)
    keys = FaultPlan((a, b, a)).stream_keys()
    assert keys[0] == (*fault_digest(a), 0) and keys[2] == (*fault_digest(a), 1)
    assert keys[1] == (*fault_digest(b), 0) == FaultPlan((Crash(5, (1,)), b)).stream_keys()[1]
    assert len(fault_digest(a)) == DIGEST_WORDS and all(0 <= w < 2**32 for w in keys[0])
    assert fault_digest(Drop(0, 1)) == fault_digest(Drop(0, 1.0))  # one fault, one identity
    assert fault_digest(Drop(0, 0.2)) != fault_digest(Drop(1, 0.2))
    assert fault_digest(Drop(0, 0.2, src=(1,))) != fault_digest(Drop(0, 0.2, dst=(1,)))


def test_identical_faults_draw_independently_and_keep_their_draws_when_moved() -> None:
    a = Drop(0, 0.5)
    two = LinkModel(FaultPlan((a, a)), 9, 1).fates(4)[0]
    one = LinkModel(FaultPlan((a,)), 9, 1).fates(4)[0]
    assert two.sum() > one.sum()  # two independent 50 % drops lose more than one
    moved = LinkModel(FaultPlan((Crash(3, LEADER), Latency(0, 1), a)), 9, 1).fates(4)[0]
    assert (moved == one).all()
