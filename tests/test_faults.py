"""Fault injection: the pure model, both engines, and real processes over a real Zenoh router."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bus import router, run_world_and_robots, stop

from launcher import cli
from launcher.engine import run_inprocess
from model.spec import spec_for
from wire import keys
from wire.messages import decode_inbox, decode_truth
from world.faultmetrics import LeaderTrace, components, fault_metrics, recovery_step, settled
from world.faults import (
    BODY_KINDS,
    KINDS,
    Crash,
    Drop,
    FaultPlan,
    Latency,
    LinkModel,
    Partition,
    delivery_fate,
    kind_of,
    load_scenario,
)
from world.world import World, WorldConfig

pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "scenarios" / "example.toml"
SENSING = ROOT / "scenarios" / "sensing.toml"


# -- the plan -----------------------------------------------------------------------------------
def test_example_scenarios_have_every_kind_and_round_trip() -> None:
    """example.toml has every kind but the sensor and wheel ones (it is a golden run's
    plan), sensing.toml has those."""
    plan = load_scenario(EXAMPLE).check(11, 1200)
    body = load_scenario(SENSING).check(11, 1200)
    assert {kind_of(f) for f in plan.faults} == set(KINDS) - set(BODY_KINDS)
    assert {kind_of(f) for f in body.faults} == set(BODY_KINDS)
    for p in (plan, body):
        assert FaultPlan.from_json(p.to_json()) == p


BAD_SCENARIOS = [
    ('[[fault]]\nkind = "meteor"\nstep = 1', "unknown fault kind 'meteor'"),
    ('[[fault]]\nkind = "crash"\nids = [99]\nstep = 1', "robot id 99 in ids is not in [0, 4]"),
    ('[[fault]]\nkind = "crash"\nids = [1]\nstep = 5000', "step 5000 is not in [0, 999]"),
    ('[[fault]]\nkind = "drop"\np = 1.5\nstep = 0', "p 1.5 is not in [0, 1]"),
    ('[[fault]]\nkind = "restart"\nids = [2]\nstep = 10', "robot 2 is not crashed before step 10"),
    ('[[fault]]\nkind = "pause"\nids = [2]\nstep = 10\nuntil = 5', "until 5 is not in [11, 1000]"),
    ('[[fault]]\nkind = "crash"\nids = [1]\nstep = 1\ncolour = "red"', "unknown key 'colour'"),
    ('[[fault]]\nkind = "latency"\nstep = 1', "missing key 'ticks'"),
    ('[[fault]]\nkind = "badactor"\nmode = "nice"\nstep = 1', "mode must be one of"),
    ('[[fault]]\nkind = "crash"\nids = [1]\nstep = 1\n[[fault]]\nkind = "crash"\nids = [1]\n'
     'step = 2', "robot 1 is already crashed at step 1"),
    ('[[fault]]\nkind = "crash"\nids = [1]\nstep = 1\nremove = true\n[[fault]]\n'
     'kind = "restart"\nids = [1]\nstep = 2', "body was removed"),
    ('[[fault]]\nkind = "arrive"\nids = [0]\nstep = 5', "robot 0 starts as the leader"),
    ('[[fault]]\nkind = "arrive"\nids = [2]\nstep = 0', "does not arrive (step >= 1)"),
    ('[[fault]]\nkind = "arrive"\nids = [2]\nstep = 5\nnear_m = 20.0', "near_m 20.0 is not in"),
    ('[[fault]]\nkind = "arrive"\nids = "leader"\nstep = 5', "arrive needs robot ids"),
    ('[[fault]]\nkind = "arrive"\nids = [2]\nstep = 50\n[[fault]]\nkind = "drop"\np = 0.1\n'
     'step = 10\nsrc = [2]', "robot 2 arrives only at step 50"),
    ('[[fault]]\nkind = "arrive"\nids = [2]\nstep = 50\n[[fault]]\nkind = "arrive"\n'
     'ids = [2, 3]\nstep = 60', "robot 2 already arrives at step 50"),
    ('[[fault]]\nkind = "crash"\nids = [2]\nstep = 50\nremove = true\n[[fault]]\n'
     'kind = "arrive"\nids = [2]\nstep = 50', "robot 2 arrives only at step 50"),
    ('[[fault]]\nkind = "dropout"\np = 1.2\nstep = 0', "p 1.2 is not in [0, 1]"),
    ('[[fault]]\nkind = "dropout"\nstep = 0', "missing key 'p'"),
    ('[[fault]]\nkind = "bias"\nrange_m = "a"\nstep = 0', "range_m must be a finite number"),
    ('[[fault]]\nkind = "bias"\nbearing_rad = 4.0\nstep = 0', "|bearing_rad| <= pi"),
    ('[[fault]]\nkind = "bias"\nrange_m = 0.1\nstep = 0\nids = [7]', "robot id 7 in ids"),
    ('[[fault]]\nkind = "actuation"\nv_rel = -0.1\nstep = 0', "actuation sigmas must be in"),
    ('[[fault]]\nkind = "actuation"\nv_rel = 0.1\nstep = 0\nids = "leader"',
     "actuation needs robot ids"),
    ('[[fault]]\nkind = "actuation"\nslip = 0.1\nstep = 0', "unknown key 'slip'"),
    ("this is = not toml [", "not TOML"),
    ("[run]\nn = 3", "unknown top-level key 'run'"),
]


@pytest.mark.parametrize("text,needle", BAD_SCENARIOS)
def test_bad_scenario_is_one_line_and_exit_2(tmp_path: Path, capsys: Any, text: str,
                                             needle: str) -> None:
    f = tmp_path / "s.toml"
    f.write_text(text)
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--n", "5", "--steps", "1000", "--scenario", str(f), "--out",
                  str(out), "--quiet"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("launcher: error: ") and needle in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("args", [["--kill", "3"], ["--kill", "9@10"], ["--drop", "2"],
                                  ["--kill-leader-at", "5000"], ["--jitter", "2"],
                                  ["--scenario", "/nonexistent.toml"], ["--dropout", "1.5"],
                                  ["--dropout", "x"], ["--bias", "0.1,9"], ["--slip", "-1"],
                                  ["--slip", "0.1,0.1,0.1"]])
def test_bad_fault_options_in_a_real_process(args: list[str], tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--n", "5", "--steps",
                        "100", "--out", str(tmp_path / "o"), *args], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "o").exists()


# -- deliveries ---------------------------------------------------------------------------------
def test_fates_depend_on_seed_and_tick_only() -> None:
    plan = FaultPlan((Drop(0, 0.3), Latency(0, 2, jitter=3)))
    a, b = LinkModel(plan, 9, 5), LinkModel(plan, 9, 5)
    fa = [a.fates(s) for s in range(60)]
    fb = [b.fates(s) for s in reversed(range(60))][::-1]  # another order, same fates
    for (da, la), (db, lb) in zip(fa, fb, strict=True):
        assert (da == db).all() and (la == lb).all()
    c = LinkModel(plan, 9, 6).fates(7)
    assert not ((c[0] == fa[7][0]).all() and (c[1] == fa[7][1]).all())
    rate = np.mean([d.mean() for d, _ in fa])
    assert 0.27 <= rate <= 0.33
    delays = np.concatenate([lat.ravel() for _, lat in fa])
    assert set(delays.tolist()) == {2, 3, 4, 5}
    d7, l7 = fa[7]
    assert delivery_fate(plan, 9, 5, 7, 1, 2) == (None if d7[1, 2] else int(l7[1, 2]))


def test_link_faults_only_where_and_when_asked() -> None:
    m = LinkModel(FaultPlan((Drop(10, 1.0, until=20, src=(1,), dst=(2, 3)),)), 5, 1)
    d, _ = m.fates(15)
    assert d[1, 2] and d[1, 3] and d.sum() == 2
    assert not m.fates(9)[0].any() and not m.fates(20)[0].any()
    p = LinkModel(FaultPlan((Partition(5, ((0, 1), (2,)), until=10),)), 5, 1)
    g = p.groups_at(7)
    assert g is not None and g[0] == g[1] != g[2] and g[3] == g[4] not in (g[0], g[2])
    assert p.groups_at(4) is None and p.groups_at(10) is None


def test_world_delivers_a_broadcast_ticks_late() -> None:
    """Latency 2: what robot j sent at tick s reaches its neighbours at s + 3."""
    world = World(WorldConfig(n_robots=4), 1)
    world.links = LinkModel(FaultPlan((Latency(0, 2),)), 4, 1)
    for k in range(8):
        for i, data in world.inbox_bytes().items():
            inbox = decode_inbox(data, expect_to=i, check_content=False)
            assert inbox["det"], "placement puts 4 robots in range"
            got = {j: bc["sent"] for j, bc in inbox["bc"]}
            want = {j: k - 3 for j, _, _ in inbox["det"]} if k >= 3 else {}
            assert got == want
        world.apply({i: {"cmd": [0.0, 0.0], "bc": {"sent": k}} for i in world.ids})


# -- metrics on synthetic broadcasts ---------------------------------------------------------------
def _outs(spec: dict[int, tuple[str, int, int]]) -> dict[int, dict[str, Any]]:
    return {i: {"bc": {"role": r, "lid": lid, "cand": c}} for i, (r, lid, c) in spec.items()}


def test_metrics_of_a_leader_loss_and_election() -> None:
    poses = np.array([[x, 0.0, 0.0] for x in (0.0, 1.0, 2.0, 3.0)])
    trace = LeaderTrace(10.0)
    for k in range(40):
        if k < 10:
            spec = {0: ("leader", 0, -1), **{i: ("follower", 0, -1) for i in (1, 2, 3)}}
        elif k < 15:  # 0 is dead; the others still relay it
            spec = {i: ("follower", 0, -1) for i in (1, 2, 3)}
        elif k < 20:  # they notice and elect 1
            spec = {i: ("follower", -1, 1) for i in (1, 2, 3)}
        else:
            spec = {1: ("leader", 1, -1), 2: ("follower", 1, -1), 3: ("follower", 1, -1)}
        trace.record(poses, _outs(spec))
    err = [0.05] * 10 + [0.5] * 20 + [0.05] * 10
    ev = {"step": 10, "kind": "crash", "ids": [0], "detail": {"leader": False}}
    f = fault_metrics([ev], trace, err, err, 0.1)[0]
    assert f["leadership"] and f["detection_step"] == 15 and f["election_step"] == 20
    assert f["recovery_step"] == 30 and math.isclose(f["recovery_s"], 2.0)
    assert math.isclose(f["error_before_m"], 0.05) and math.isclose(f["error_after_m"], 0.275)
    assert trace.leader_changes() == [[0, [0]], [10, []], [20, [1]]]
    follower = {"step": 10, "kind": "crash", "ids": [3], "detail": {}}
    g = fault_metrics([follower], trace, err, err, 0.1)[0]
    assert not g["leadership"] and g["detection_step"] is None and g["election_step"] is None


def test_settled_means_one_leader_per_component() -> None:
    poses = np.array([[0.0, 0, 0], [1.0, 0, 0], [50.0, 0, 0], [51.0, 0, 0]])
    two = _outs({0: ("leader", 0, -1), 1: ("follower", 0, -1), 2: ("leader", 2, -1),
                 3: ("follower", 2, -1)})
    bcs = {i: o["bc"] for i, o in two.items()}
    assert components(poses, [0, 1, 2, 3], 10.0) == [[0, 1], [2, 3]]
    assert settled(components(poses, [0, 1, 2, 3], 10.0), bcs)
    near = poses.copy()
    near[2:, 0] = [2.0, 3.0]  # the parts meet: two leaders in one component
    assert not settled(components(near, [0, 1, 2, 3], 10.0), bcs)
    cut = components(near, [0, 1, 2, 3], 10.0, np.array([0, 0, 1, 1]))  # a partition
    assert cut == [[0, 1], [2, 3]] and settled(cut, bcs)
    stale = {**bcs, 3: {"role": "follower", "lid": 0, "cand": -1}}
    assert not settled(cut, stale)


def test_recovery_needs_the_error_to_stay_under() -> None:
    e = [0.5, 0.05, 0.5, 0.05, 0.05, math.nan, 0.05, 0.05]
    assert recovery_step(e, 0, 5) == 3
    assert recovery_step(e, 0, 8) == 6
    assert recovery_step(e, 0, 6) is None


# -- the in-process engine ----------------------------------------------------------------------
def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_inprocess_crash_leaves_a_silent_still_body(tmp_path: Path) -> None:
    plan = FaultPlan((Crash(100, (3,)), Crash(100, (5,), remove=True)))
    s = run_inprocess(spec_for(7, 200, 2, faults=plan), tmp_path)
    poses = [r for r in _rows(tmp_path / "poses.csv") if r["id"] == "3"]
    assert len({(r["x"], r["y"], r["theta"]) for r in poses[100:]}) == 1  # stands still
    assert len({(r["x"], r["y"]) for r in poses[:100]}) > 1
    assert s["bodies"]["3"] == {"state": "crashed", "present": True,
                                "seen_by": s["bodies"]["3"]["seen_by"]}
    assert s["bodies"]["3"]["seen_by"], "the body is still sensed"
    assert s["bodies"]["5"]["present"] is False and s["bodies"]["5"]["seen_by"] == []
    steps_3 = {int(r["step"]) for r in _rows(tmp_path / "robots.csv") if r["id"] == "3"}
    assert max(steps_3) == 99  # no outbox after the crash
    assert [e["kind"] for e in s["events"]] == ["crash", "crash"]


def test_arriving_robots_are_absent_then_set_down_beside_the_swarm() -> None:
    """Pure: before `step` nobody senses them and they are not served; at `step` each is
    1.5..near_m m from a running robot and >= 1 m from every body; the start graph of the
    others is connected; the spots are a function of the seed."""
    from world.faults import Arrive, FaultRunner
    from world.sensing import is_connected

    def run(seed: int) -> tuple[World, FaultRunner, list[dict[str, Any]]]:
        plan = FaultPlan((Arrive(30, (4, 5), near_m=3.0),)).check(6, 100)
        world = World(WorldConfig(n_robots=6), seed, plan.late_ids())
        runner = FaultRunner(plan, world, seed)
        assert is_connected(world.poses[:4], 10.0)
        evs = []
        for k in range(40):
            evs += runner.begin_tick(k)
            served = world.inbox_bytes(runner.stepped)
            dets = {i: [d[0] for d in decode_inbox(b, expect_to=i, check_content=False)["det"]]
                    for i, b in served.items()}
            if k < 30:
                assert sorted(served) == [0, 1, 2, 3]
                assert not any({4, 5} & set(d) for d in dets.values())
            else:
                assert sorted(served) == [0, 1, 2, 3, 4, 5]
            world.apply({i: {"cmd": [0.2, 0.1], "bc": {}} for i in served})
        return world, runner, evs

    world, runner, evs = run(4)
    (ev,) = evs
    assert ev["kind"] == "arrive" and ev["step"] == 30 and ev["ids"] == [4, 5]
    assert runner.state[4] == runner.state[5] == "running" and world.present.all()
    assert ev["detail"]["beside"]["4"] in (0, 1, 2, 3) and ev["detail"]["beside"]["5"] != 5
    placed = {int(i): np.array(v[:2]) for i, v in ev["detail"]["poses"].items()}
    world2, _, evs2 = run(4)
    assert evs2[0]["detail"] == ev["detail"] and (world2.poses == world.poses).all()
    assert run(5)[2][0]["detail"]["poses"] != ev["detail"]["poses"]
    # nobody running to be set down beside: the arrival is skipped, and a later crash and
    # restart of that robot leave it out (no robot served without a body)
    from world.faults import Pause, Restart

    plan = FaultPlan((Pause(5, (0, 1, 2, 3, 5), until=50), Arrive(10, (4,)),
                      Crash(20, (4,)), Restart(30, (4,)))).check(6, 100)
    w = World(WorldConfig(n_robots=6), 4, plan.late_ids())
    fr = FaultRunner(plan, w, 4)
    evs = [e for k in range(40) for e in fr.begin_tick(k)]
    skipped = [e for e in evs if e["kind"] == "arrive"][0]
    assert skipped["ids"] == [] and skipped["detail"]["skipped"] == [4]
    assert fr.state[4] == "absent" and not w.present[4] and 4 not in fr.stepped
    # where they were set down, against the bodies at tick 30 (replayed without them)
    world3 = World(WorldConfig(n_robots=6), 4, (4, 5))
    for _ in range(30):
        world3.apply({i: {"cmd": [0.2, 0.1], "bc": {}} for i in range(4)})
    for i, p in placed.items():
        j = ev["detail"]["beside"][str(i)]
        anchor = world3.poses[j, :2] if j < 4 else placed[j]
        assert 1.5 <= float(np.hypot(*(p - anchor))) <= 3.0
        others = [world3.poses[k, :2] for k in range(4)] + [placed[k] for k in placed if k < i]
        assert min(float(np.hypot(*(p - q))) for q in others) >= 1.0


# -- real processes -----------------------------------------------------------------------------
def spawn(tmp: Path, *args: str, timeout: float = 180, record: bool = False
          ) -> tuple[int, dict[str, Any], str]:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--out", str(tmp),
                        "--quiet", *([] if record else ["--no-record"]), *args],
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, json.loads((tmp / "summary.json").read_text()), p.stderr


def robot_procs(s: dict[str, Any], rid: int) -> list[dict[str, Any]]:
    return [p for p in s["processes"] if p["role"] == "robot" and p["id"] == rid]


@pytest.fixture(scope="module")
def leader_kill(tmp_path_factory: Any) -> dict[str, Any]:
    """N = 11, leader killed at step 300 of 1200 (the issue's figure run)."""
    rc, s, err = spawn(tmp_path_factory.mktemp("lk"), "--n", "11", "--steps", "1200",
                       "--seed", "1", "--kill-leader-at", "300")
    assert rc == 0, err
    return s


def test_leader_kill_is_a_real_sigkill_and_the_body_stays(leader_kill: dict[str, Any]) -> None:
    s = leader_kill
    (p0,) = robot_procs(s, 0)
    assert p0["signal"] == "SIGKILL" and p0["fault"] == "crash"
    assert s["unexpected_exits"] == []
    assert all(p.get("exit_code") == 0 for p in s["processes"] if p is not p0)
    (act,) = s["fault_actions"]
    assert act["kind"] == "crash" and act["id"] == 0 and act["signal"] == "SIGKILL"
    (ev,) = s["events"]
    assert ev["kind"] == "crash" and ev["ids"] == [0] and ev["step"] == 300
    assert ev["detail"]["leader"] and ev["detail"]["signalled"]
    assert s["bodies"]["0"]["present"] and len(s["bodies"]["0"]["seen_by"]) >= 3
    m = s["messages"]
    assert m["sent"] == m["delivered"] == 11 * 300 + 10 * 900 and m["missed"] == 0
    ref = run_inprocess(spec_for(11, 1200, 1, faults=FaultPlan((Crash(300, "leader"),))), None)
    assert s["final_poses"] == ref["final_poses"]  # a lockstep fault run is reproducible
    assert s["faults"] == ref["faults"]


def test_leader_kill_one_new_leader_and_the_v_reforms(leader_kill: dict[str, Any]) -> None:
    f = leader_kill["faults"][0]
    assert f["detection_s"] is not None and f["detection_s"] <= f["election_s"] <= 3.0  # 2.2
    (new,) = f["leaders_at_end"]
    assert new != 0
    changes = leader_kill["leaders_over_time"]
    assert all(len(ids) <= 1 for _, ids in changes)  # never two at once: the swarm is whole
    assert f["recovery_s"] is not None and f["recovery_s"] <= 40.0  # 17.7 s measured (session 3)
    assert f["error_after_m"] < 0.05
    assert leader_kill["min_separation_after_formed_m"] >= 0.5


def test_three_followers_killed_at_once_the_rest_reform(tmp_path: Path) -> None:
    rc, s, err = spawn(tmp_path, "--n", "11", "--steps", "1200", "--seed", "1",
                       *("--kill", "3@300", "--kill", "4@300", "--kill", "5@300"))
    assert rc == 0, err
    for i in (3, 4, 5):
        assert robot_procs(s, i)[0]["signal"] == "SIGKILL"
    assert s["unexpected_exits"] == [] and len(s["events"]) == 3
    f = s["faults"][0]
    assert f["recovery_s"] is not None and f["error_after_m"] < 0.05  # measured 0.007 m
    assert s["valid_v"], s["v_problems"]  # over the 8 robots left
    assert s["min_separation_after_formed_m"] >= 0.5


@pytest.mark.parametrize("args,kind", [(["--drop", "0.2"], "dropped"),
                                       (["--latency", "5"], "delayed")])
def test_lossy_or_late_links_still_converge(tmp_path: Path, args: list[str], kind: str) -> None:
    rc, s, err = spawn(tmp_path, "--n", "7", "--steps", "600", "--seed", "1", *args)
    assert rc == 0, err
    assert s["convergence_step"] is not None and s["mean_error_m"] <= 0.05  # 0.011 measured
    links = s["links"]
    if kind == "dropped":
        assert 0.17 <= links["dropped"] / (links["dropped"] + links["delivered"]) <= 0.23
    else:
        assert links["delayed"] == links["delivered"] > 0


def test_scenario_distributed_equals_inprocess(tmp_path: Path) -> None:
    """Every fault kind in one lockstep run: the same trajectories as in one process; and
    recorded: each fault once at its step, who leads, the processes (restart included)."""
    rc, s, err = spawn(tmp_path, "--n", "11", "--steps", "1000", "--seed", "3", "--scenario",
                       str(EXAMPLE), record=True)
    assert rc == 0, err
    ref = run_inprocess(spec_for(11, 1000, 3, faults=load_scenario(EXAMPLE)), None)
    assert s["final_poses"] == ref["final_poses"]
    assert s["links"] == ref["links"] and s["leaders_over_time"] == ref["leaders_over_time"]
    assert [(e["step"], e["kind"], e["ids"]) for e in s["events"]] == \
        [(e["step"], e["kind"], e["ids"]) for e in ref["events"]]
    last = ref["events"][-1]  # "leader" at step 900: whoever leads after the partition
    assert last["kind"] == "crash" and last["detail"]["leader"] and len(last["ids"]) == 1
    assert [(a["kind"], a["id"]) for a in s["fault_actions"]] == [
        ("pause", 4), ("resume", 4), ("crash", 7), ("restart", 7), ("badactor", 3),
        ("crash", last["ids"][0])]
    old7, new7 = robot_procs(s, 7)
    assert old7["signal"] == "SIGKILL" and new7["restart"] and new7["exit_code"] == 0
    assert s["messages"]["invalid"] == 0  # the malformed burst: refused at the router
    from test_recording import events, leader_changes

    from world.faults import describe_event

    ev = events(tmp_path / "run.rrd")
    faults = [(k, e) for k, e in ev if e.startswith("fault ")]
    assert sorted(faults) == sorted((e["step"], describe_event(e)) for e in s["events"])
    assert leader_changes(ev) == s["leaders_over_time"]
    (rec,) = [p for p in s["processes"] if p["role"] == "recorder"]
    assert rec["exit_code"] == 0 and len(s["processes"]) == 1 + 1 + 1 + 12  # + bad actor
    assert any(f"robot 7 pid {old7['pid']}: SIGKILL (planned crash)" in e for _, e in ev)


def test_paused_and_restarted_robots_rejoin(tmp_path: Path) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text('[[fault]]\nkind = "pause"\nids = [2]\nstep = 300\nuntil = 400\n'
                    '[[fault]]\nkind = "crash"\nids = [4]\nstep = 300\n'
                    '[[fault]]\nkind = "restart"\nids = [4]\nstep = 450\n')
    rc, s, err = spawn(tmp_path / "o", "--n", "7", "--steps", "1000", "--seed", "2",
                       "--scenario", str(plan))
    assert rc == 0, err
    assert [(a["kind"], a["id"], a.get("signal")) for a in s["fault_actions"]] == [
        ("pause", 2, "SIGSTOP"), ("crash", 4, "SIGKILL"), ("resume", 2, "SIGCONT"),
        ("restart", 4, None)]
    assert "not_up" not in s["events"][3]["detail"]
    rows = _rows(tmp_path / "o" / "robots.csv")
    for rid in (2, 4):
        tail = [float(r["err"]) for r in rows if r["id"] == str(rid) and int(r["step"]) >= 900]
        assert len(tail) == 100 and max(tail) < 0.1, (rid, max(tail))
    paused = [int(r["step"]) for r in rows if r["id"] == "2" and 300 <= int(r["step"]) < 400]
    assert paused == []  # a stopped process sends nothing


def test_a_pause_longer_than_the_lease_is_waited_for_on_resume(tmp_path: Path) -> None:
    """Stopped for 3 s (300 ticks at 100 Hz), robot 2's 2 s Zenoh lease expires and its
    token goes; at the resume the world waits for the token to come back (its session
    reconnects: a few ticks at 100 Hz) before tick 320 goes on, instead of ticking on
    without the robot (a lockstep run under load did that: it lost bit-equality)."""
    plan = tmp_path / "p.toml"
    plan.write_text('[[fault]]\nkind = "pause"\nids = [2]\nstep = 20\nuntil = 320\n')
    rc, s, err = spawn(tmp_path / "o", "--n", "4", "--steps", "360", "--seed", "2", "--rate",
                       "100", "--scenario", str(plan))
    assert rc == 0, err
    ev2 = [(e["event"], e["tick"]) for e in s["liveliness_events"] if e["robot"] == 2]
    assert ev2[0] == ("up", 0) and ev2[1][0] == "down" and 20 <= ev2[1][1] < 320, ev2
    assert ev2[2] == ("up", 320), ev2  # back while the world waited at the resume tick
    (resume,) = [e for e in s["events"] if e["kind"] == "resume"]
    assert "not_up" not in resume["detail"]


def test_partition_cuts_every_delivery_between_groups(tmp_path: Path) -> None:
    """An observer on the bus reads every inbox: no broadcast crosses the cut while it lasts;
    each part has one leader while split, and the healed swarm one in all."""
    n, steps, run = 7, 900, "part"
    scen = tmp_path / "p.toml"
    scen.write_text('[[fault]]\nkind = "partition"\ngroups = [[0, 1, 2]]\nstep = 500\n'
                    'until = 700\n')
    group = {i: 0 if i < 3 else 1 for i in range(n)}
    cross = {"during": 0, "outside": 0}
    heard: dict[tuple[int, int], list[int]] = {}  # (tick, robot) -> broadcasts its inbox had
    truth: dict[int, list[list[int]]] = {}  # tick -> world/tick `det` (the recording's lines)
    lock = threading.Lock()
    with router() as (sess, ep):
        def on_in(sample: Any) -> None:
            msg = decode_inbox(sample.payload.to_bytes())
            c = sum(group[j] != group[msg["to"]] for j, _ in msg["bc"])
            with lock:
                cross["during" if 500 <= msg["tick"] < 700 else "outside"] += c
                heard[(msg["tick"], msg["to"])] = [j for j, _ in msg["bc"]]

        def on_tick(sample: Any) -> None:
            t = decode_truth(sample.payload.to_bytes(), n)
            with lock:
                truth[t["tick"]] = t["det"]

        subs = [sess.declare_subscriber(keys.all_robot_in(run), on_in),
                sess.declare_subscriber(keys.world_tick(run), on_tick)]
        world, robots = run_world_and_robots(ep, run, n, steps, tmp_path / "o",
                                             world_args=("--scenario", str(scen)))
        try:
            assert world.wait(timeout=120) == 0
            assert robots.wait(timeout=30) == 0
        finally:
            stop([world, robots])
            for sub in subs:
                sub.undeclare()
    assert cross["during"] == 0 and cross["outside"] > 100
    assert len(truth) == steps and all(  # what each robot heard is what the recording shows
        truth[k][i] == heard.get((k, i), []) for k in range(steps) for i in range(n))
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["links"]["partitioned"] > 0
    assert [e["kind"] for e in s["events"]] == ["partition", "heal"]
    split, heal = s["faults"]
    assert split["election_s"] is not None and split["election_s"] <= 3.0  # 2.1 s measured
    changes = s["leaders_over_time"]

    def leaders_at(k: int) -> list[int]:
        return [ids for t, ids in changes if t <= k][-1]

    for k in range(split["election_step"], 700):  # one leader in each part
        assert sorted(group[i] for i in leaders_at(k)) == [0, 1], k
    assert heal["election_s"] is not None
    assert all(len(leaders_at(k)) == 1 for k in range(heal["election_step"], steps))


def test_bad_actor_is_refused_by_the_router(tmp_path: Path) -> None:
    """An authenticated robot-like identity exceeding its rights (docs/faults.md): malformed
    messages on a robot's keys, spoofed outboxes (it cannot even see the inbox to answer),
    forged statuses: the router's access control drops all of it. The run completes, every
    robot to the end, with the trajectories of the in-process engine (where the bad actor is
    logged only). Before access control the spoofs won races and a forged "done" sent the
    robots home (exit 1)."""
    scen = tmp_path / "b.toml"
    scen.write_text('[[fault]]\nkind = "badactor"\nmode = "malformed"\ntarget = 1\ncount = 20\n'
                    'step = 100\n[[fault]]\nkind = "badactor"\nmode = "spoof"\ntarget = 2\n'
                    'count = 30\nstep = 200\n[[fault]]\nkind = "badactor"\nmode = "status"\n'
                    'target = 0\ncount = 1\nstep = 450\n')
    rc, s, err = spawn(tmp_path / "o", "--n", "5", "--steps", "1200", "--seed", "2",
                       "--scenario", str(scen))
    assert rc == 0, err
    assert s["end"]["ok"] is True and s["steps"] == 1200 and s["unexpected_exits"] == []
    reports = {r["mode"]: r for r in s["badactor"]}
    assert set(reports) == {"malformed", "spoof", "status"}
    assert sum(reports["malformed"]["sent"].values()) == 20  # it tried
    assert reports["spoof"]["ticks"] == []  # it never saw robot 2's inbox
    assert sum(reports["status"]["sent"].values()) == 5
    m = s["messages"]
    assert m["invalid"] == m["duplicate"] == m["late"] == m["missed"] == 0
    assert m["delivered"] == 5 * 1200  # nobody went home on the forged "done"
    assert not any("signal" in a for a in s["fault_actions"])
    assert all(p.get("exit_code") == 0 for p in s["processes"] if p["role"] == "robot")
    ref = run_inprocess(spec_for(5, 1200, 2, faults=load_scenario(scen)), None)
    assert s["final_poses"] == ref["final_poses"]
    assert s["leaders_over_time"] == ref["leaders_over_time"]


def test_bad_actor_forged_inbox_is_refused(tmp_path: Path) -> None:
    """A forged inbox with a far-future tick on robot 2's inbox key used to silence it (it
    dropped every later real inbox as stale); the router now refuses the put, and robot 2
    answers to the end (real-time mode, as before)."""
    scen = tmp_path / "b.toml"
    scen.write_text('[[fault]]\nkind = "badactor"\nmode = "inbox"\ntarget = 2\ncount = 1\n'
                    'step = 40\n')
    rc, s, err = spawn(tmp_path / "o", "--n", "3", "--steps", "200", "--rate", "50",
                       "--scenario", str(scen))
    assert rc == 0, err
    assert [sum(r["sent"].values()) for r in s["badactor"]] == [1]  # it tried
    rows = _rows(tmp_path / "o" / "robots.csv")
    for rid in ("1", "2"):
        assert max(int(r["step"]) for r in rows if r["id"] == rid) == 199


def test_fault_suite_writes_a_table_and_plots(tmp_path: Path) -> None:
    from launcher.faultexp import run_fault_suite

    rows = run_fault_suite(tmp_path, names=["crash-restart"])
    assert [(r["event"], r["step"]) for r in rows] == [("crash", 300), ("restart", 500)]
    assert rows[1]["recovery_s"] is not None  # the restarted robot rejoins
    text = (tmp_path / "faults.md").read_text()
    assert "| crash-restart | 1 | restart | 500 |" in text
    assert len(_rows(tmp_path / "faults.csv")) == 2
    for png in ("faults_crash-restart.png", "faults_overview.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"


def test_suite_plans_survive_the_scenario_format(tmp_path: Path) -> None:
    """`--engine distributed` hands each plan to `launcher spawn` as a scenario file."""
    from launcher.faultexp import SUITE

    for sc in SUITE:
        f = tmp_path / f"{sc.name}.toml"
        f.write_text(sc.plan.to_toml())
        assert load_scenario(f) == sc.plan, sc.name
