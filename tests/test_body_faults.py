"""Sensor and wheel faults (bias, dropout, actuation): the world's seeded model, the command
line, both engines bit for bit, and the recording's event log."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from launcher.engine import run_inprocess
from model.faultplan import (
    Actuation,
    Bias,
    Crash,
    Dropout,
    FaultError,
    FaultPlan,
    body_plan_from_options,
)
from model.kinematics import V_MAX_MPS, W_MAX_RPS
from model.spec import spec_for
from wire.messages import decode_inbox
from world.faults import BodyFaults, FaultRunner
from world.world import World, WorldConfig

pytestmark = pytest.mark.timeout(240)


def inboxes(plan: FaultPlan, n: int = 7, seed: int = 3, ticks: int = 1,
            ) -> list[dict[int, dict[str, Any]]]:
    """The decoded inboxes of `ticks` ticks of a still world (nobody moves)."""
    world = World(WorldConfig(n), seed)
    FaultRunner(plan, world, seed, 0)
    out = []
    for _ in range(ticks):
        world.broadcasts = {i: {"role": "follower"} for i in world.ids}  # anything to carry
        out.append({i: decode_inbox(b, i, check_content=False)
                    for i, b in world.inbox_bytes().items()})
        world.apply({})
    return out


def test_bias_shifts_the_named_sensors_only_and_only_while_active() -> None:
    clean = inboxes(FaultPlan(), ticks=3)
    biased = inboxes(FaultPlan((Bias(1, range_m=0.05, bearing_rad=-0.02, until=2,
                                     ids=(2, 4)),)), ticks=3)
    for k in (0, 2):
        assert biased[k] == clean[k]
    for i, box in biased[1].items():
        ref = clean[1][i]["det"]
        if i not in (2, 4):
            assert box["det"] == ref
            continue
        assert [d[0] for d in box["det"]] == [d[0] for d in ref] and ref
        for (_, r, b), (_, r0, b0) in zip(box["det"], ref, strict=True):
            assert r == pytest.approx(r0 + 0.05, abs=1e-12)
            assert math.remainder(b - b0 + 0.02, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_dropout_loses_detections_not_broadcasts_at_its_rate() -> None:
    n, p = 12, 0.3
    clean = inboxes(FaultPlan(), n=n, ticks=40)
    lossy = inboxes(FaultPlan((Dropout(0, p),)), n=n, ticks=40)
    kept = total = 0
    for box0, box in zip(clean, lossy, strict=True):
        for i in box0:
            assert box[i]["bc"] == box0[i]["bc"]  # every broadcast still arrives
            ids = [d[0] for d in box[i]["det"]]
            assert set(ids) <= {d[0] for d in box0[i]["det"]}
            assert box[i]["det"] == [d for d in box0[i]["det"] if d[0] in ids]
            kept, total = kept + len(ids), total + len(box0[i]["det"])
    assert total > 1000 and abs(1 - kept / total - p) < 0.04


def test_dropout_draws_depend_on_seed_fault_and_tick_only() -> None:
    """Adding another fault (before it in the plan) leaves the losses as they were; another
    seed changes them."""
    d = Dropout(0, 0.4, ids=(1, 3, 5))
    a = inboxes(FaultPlan((d,)), ticks=3)
    b = inboxes(FaultPlan((Crash(2, (6,)), Bias(0, 0.0, 0.0, ids=(6,)), d)), ticks=2)
    assert [[box[i]["det"] for i in (1, 3, 5)] for box in a[:2]] == \
        [[box[i]["det"] for i in (1, 3, 5)] for box in b]
    c = inboxes(FaultPlan((d,)), seed=4, ticks=3)
    assert [box[1]["det"] for box in c] != [box[1]["det"] for box in a]
    assert all(a[0][i]["det"] == inboxes(FaultPlan())[0][i]["det"] for i in (0, 2, 4, 6))


def test_actuation_slips_running_robots_within_the_speed_limits() -> None:
    n = 6
    body = BodyFaults(FaultPlan((Actuation(5, v_rel=0.5, w_rel=0.5, v_abs_mps=0.3,
                                           w_abs_rps=0.5, until=10, ids=(1, 2, 3)),)), n, 1)
    cmd = np.tile([0.45, 1.9], (n, 1))
    assert body.actuate(4, cmd, list(range(n)), WorldConfig(n).limits) is cmd
    seen = []
    for k in range(5, 10):
        u = body.actuate(k, cmd, [0, 1, 2], WorldConfig(n).limits)
        assert np.array_equal(u[[0, 3, 4, 5]], cmd[[0, 3, 4, 5]])  # not named or not running
        assert np.all((u[:, 0] >= 0) & (u[:, 0] <= V_MAX_MPS) & (np.abs(u[:, 1]) <= W_MAX_RPS))
        assert not np.array_equal(u[1:3], cmd[1:3])
        seen.append(u[1:3].copy())
        again = body.actuate(k, cmd, [0, 1, 2], WorldConfig(n).limits)
        assert np.array_equal(again, u)  # a function of (seed, fault, tick)
    assert len({a.tobytes() for a in seen}) == 5
    assert body.counters["commands_slipped"] == 20


def test_a_crashed_body_does_not_slip(tmp_path: Path) -> None:
    plan = FaultPlan((Crash(50, (3,)), Actuation(0, v_rel=0.3, w_rel=0.3, v_abs_mps=0.05,
                                                 w_abs_rps=0.2)))
    s = run_inprocess(spec_for(6, 150, 2, faults=plan), tmp_path)
    rows = [r.split(",") for r in (tmp_path / "poses.csv").read_text().splitlines()[1:]]
    p3 = [r[2:] for r in rows if r[1] == "3" and int(r[0]) >= 51]
    assert len(p3) == 99 and len({tuple(p) for p in p3}) == 1
    assert s["body_faults"]["commands_slipped"] > 0


def test_the_command_line_shorthands() -> None:
    plan = body_plan_from_options("0.02", "0.1", "0.05,0.01")
    assert plan.faults == (Bias(0, 0.02, 0.0), Dropout(0, 0.1),
                           Actuation(0, 0.05, 0.05, 0.01, 0.01))
    for args, needle in ((("a", None, None), "--bias must be"), ((None, "2", None), "--dropout"),
                         ((None, None, "1,2,3"), "--slip must be")):
        with pytest.raises(FaultError, match=needle):
            body_plan_from_options(*args)


def run(cmd: str, out: Path, *args: str, record: bool = False) -> dict[str, Any]:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", cmd, "--out", str(out),
                        "--quiet", *([] if record else ["--no-record"]), *args],
                       capture_output=True, text=True, timeout=200)
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text())  # type: ignore[no-any-return]


def test_spawn_equals_simulate_with_sensor_and_wheel_faults(tmp_path: Path) -> None:
    """All three kinds at once (and noise): both engines give the same run bit for bit, and
    the recording's event log has each fault at its step."""
    scen = tmp_path / "s.toml"
    scen.write_text('[[fault]]\nkind = "noise"\nstep = 0\nrange_m = 0.01\n'
                    '[[fault]]\nkind = "bias"\nstep = 20\nuntil = 120\nrange_m = 0.03\n'
                    'bearing_rad = 0.01\nids = [1, 3]\n'
                    '[[fault]]\nkind = "actuation"\nstep = 40\nv_rel = 0.1\nw_rel = 0.1\n'
                    'w_abs_rps = 0.02\n')
    args = ["--n", "6", "--steps", "200", "--seed", "2", "--dropout", "0.15", "--scenario",
            str(scen)]
    sim = run("simulate", tmp_path / "sim", *args, record=True)
    spa = run("spawn", tmp_path / "spawn", *args, record=True)
    assert sim["final_poses"] == spa["final_poses"]
    for key in ("body_faults", "mean_error_m", "min_separation_m", "final_targets"):
        assert sim[key] == spa[key], key
    assert sim["body_faults"]["detections_lost"] > 0
    assert [(e["step"], e["kind"]) for e in sim["events"]] == [
        (0, "noise"), (0, "dropout"), (20, "bias"), (40, "actuation"), (120, "bias_end")]
    from test_recording import events

    lines = [(k, e) for k, e in events(tmp_path / "sim" / "run.rrd") if e.startswith("fault ")]
    spawned = [(k, e) for k, e in events(tmp_path / "spawn" / "run.rrd")
               if e.startswith("fault ")]
    assert sorted(spawned) == sorted(lines)  # the recorder process hears them on the bus
    assert [(k, e.split(" (")[0]) for k, e in lines] == [
        (0, "fault noise at step 0"), (0, "fault dropout at step 0"),
        (20, "fault bias robots [1, 3] at step 20"), (40, "fault actuation at step 40"),
        (120, "fault bias_end robots [1, 3] at step 120")]
