"""The distributed emulator with real processes over a real Zenoh router on loopback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bus import alive, descendants, router, run_world_and_robots, start, stop, wait_until

from launcher.engine import run_inprocess
from model.spec import spec_for
from wire import keys
from wire.messages import decode_inbox, decode_truth, encode, outbox_message
from wire.status import encode_status

pytestmark = pytest.mark.timeout(240)


def spawn(tmp: Path, *args: str, timeout: float = 180) -> tuple[int, dict]:  # type: ignore[type-arg]
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--out", str(tmp),
                        "--quiet", "--no-record", *args], capture_output=True, text=True,
                       timeout=timeout)
    return p.returncode, json.loads((tmp / "summary.json").read_text())


def max_pose_diff(a: dict, b: dict) -> float:  # type: ignore[type-arg]
    return max(abs(x - y) for k in a for x, y in zip(a[k], b[k], strict=True))


def test_spawn_with_noise_and_error_filter_equals_simulate(tmp_path: Path) -> None:
    """--error-filter reaches the robot processes: under sensor noise (a seeded world
    draw), the distributed run equals the in-process one with the same filter, and differs
    from the unfiltered one."""
    from world.faults import FaultPlan, Noise

    scen = tmp_path / "noise.toml"
    scen.write_text('[[fault]]\nkind = "noise"\nstep = 0\nrange_m = 0.02\nbearing_rad = 0.01\n')
    rc, s = spawn(tmp_path / "d", "--n", "5", "--steps", "300", "--seed", "2",
                  "--error-filter", "0.3", "--scenario", str(scen))
    assert rc == 0 and s["error_filter"] == 0.3
    plan = FaultPlan((Noise(0, 0.02, 0.01),))
    ref = run_inprocess(spec_for(5, 300, 2, error_filter=0.3, faults=plan), None)
    assert max_pose_diff(s["final_poses"], ref["final_poses"]) <= 1e-9
    raw = run_inprocess(spec_for(5, 300, 2, faults=plan), None)
    assert max_pose_diff(raw["final_poses"], ref["final_poses"]) > 1e-3


def test_spawn_n7_converges_and_equals_simulate(tmp_path: Path) -> None:
    rc, s = spawn(tmp_path / "d", "--n", "7", "--steps", "1000", "--seed", "2")
    assert rc == 0
    ref = run_inprocess(spec_for(7, 1000, 2), None)
    assert s["mode"] == "distributed"
    assert max_pose_diff(s["final_poses"], ref["final_poses"]) <= 1e-9
    assert s["mean_error_m"] == ref["mean_error_m"] and s["mean_error_m"] <= 0.05
    assert s["convergence_step"] is not None and s["valid_v"]
    assert s["min_separation_m"] >= 0.5
    m = s["messages"]
    assert m["sent"] == m["delivered"] == 7 * 1000 and m["invalid"] == m["late"] == 0
    procs = s["processes"]
    assert len(procs) == 8 and all(p.get("exit_code") == 0 for p in procs)
    assert {p["role"] for p in procs} == {"world", "robot"}
    assert not any(alive(p["pid"]) for p in procs)


@pytest.mark.parametrize("router", ["world", "launcher"])
def test_either_process_as_the_router_equals_simulate(tmp_path: Path, router: str) -> None:
    """The world as the run's router (the default) or the launcher (`--bus-router
    launcher`, one more hop): the transport changes, the lockstep run does not."""
    rc, s = spawn(tmp_path / "d", "--n", "5", "--steps", "200", "--seed", "3",
                  "--bus-router", router)
    assert rc == 0, s.get("end")
    ref = run_inprocess(spec_for(5, 200, 3), None)
    assert max_pose_diff(s["final_poses"], ref["final_poses"]) <= 1e-9
    m = s["messages"]
    assert m["sent"] == m["delivered"] == 5 * 200 and m["missed"] == m["late"] == 0
    assert all(p.get("exit_code") == 0 for p in s["processes"])


def test_observer_sees_no_inbox_beyond_range(tmp_path: Path) -> None:
    """An observer on the bus checks every inbox against the ground truth of its tick."""
    n, steps, run = 9, 300, "obs"
    inboxes: dict[int, list[dict]] = {}  # type: ignore[type-arg]
    truth: dict[int, np.ndarray] = {}
    lock = threading.Lock()
    with router() as (s, ep):
        def on_in(sample) -> None:  # type: ignore[no-untyped-def]
            msg = decode_inbox(sample.payload.to_bytes())
            with lock:
                inboxes.setdefault(msg["tick"], []).append(msg)

        def on_truth(sample) -> None:  # type: ignore[no-untyped-def]
            t = decode_truth(sample.payload.to_bytes(), n)
            with lock:
                truth[t["tick"]] = t["poses"]

        subs = [s.declare_subscriber(keys.all_robot_in(run), on_in),
                s.declare_subscriber(keys.world_tick(run), on_truth)]
        world, robots = run_world_and_robots(ep, run, n, steps, tmp_path,
                                             config_file=True)  # --zenoh-config path
        try:
            assert world.wait(timeout=120) == 0
            assert robots.wait(timeout=30) == 0
        finally:
            stop([world, robots])
            for sub in subs:
                sub.undeclare()
    checked = 0
    for tick, msgs in inboxes.items():
        poses = truth[tick]
        for msg in msgs:
            me = poses[msg["to"]]
            det_ids = [d[0] for d in msg["det"]]
            assert [b[0] for b in msg["bc"]] == [j for j in det_ids if any(
                b[0] == j for b in msg["bc"])]  # broadcasts only of detected robots
            for j, r, _ in msg["det"]:
                true_r = math.hypot(*(poses[j, :2] - me[:2]))
                assert true_r <= 10.0 + 1e-9 and abs(true_r - r) < 1e-9
            in_range = {j for j in range(n) if j != msg["to"]
                        and math.hypot(*(poses[j, :2] - me[:2])) <= 10.0}
            assert set(det_ids) == in_range
            checked += 1
    assert checked == n * steps


HOSTILE = [
    b"\x00garbage\xff",
    encode({**outbox_message({"id": 3, "seq": 1, "tick": 5, "cmd": [0.1, 0.0], "bc": {},
                              "tel": {}}), "schema": 99}),
    encode(outbox_message({"id": 3, "seq": 1, "tick": 5, "cmd": [math.nan, 0.0], "bc": {},
                           "tel": {}})),
    b"\x91" * 300_000,  # oversized
]


def test_hostile_messages_are_counted_and_dropped(tmp_path: Path) -> None:
    n, steps, run = 5, 2500, "hostile"  # long enough that the burst lands mid-run
    from agents.robot import Robot, make_config

    other = Robot(4, make_config(), 3, leader=False)
    inbox = {"to": 4, "seq": 0, "tick": 10**6, "t": 0.0, "heading": 0.0, "det": [], "bc": []}
    wrong_id = encode(outbox_message(other.step(inbox)))  # robot 4's outbox, sent on 3's key
    bad = [*HOSTILE, wrong_id]
    far = Robot(3, make_config(), 3, leader=False).step({**inbox, "to": 3})
    far_tick = encode(outbox_message(far))  # robot 3's own key, tick 10**6 ahead
    half_relay = outbox_message({**far, "tick": 1})
    half_relay["bc"] = {**half_relay["bc"], "lh": 0.5, "lx": None}  # would crash a relay
    foreign = outbox_message({**far, "id": 50})  # an id beyond n, on its own key
    with router() as (s, ep):
        world, robots = run_world_and_robots(ep, run, n, steps, tmp_path)
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        pub = s.declare_publisher(keys.robot_out(run, 3), congestion_control=block)
        sent = 0
        try:
            wait_until(lambda: (tmp_path / "swarm.csv").exists(), 60, "the run to start")
            pub50 = s.declare_publisher(keys.robot_out(run, 50), congestion_control=block)
            odd = s.declare_publisher(f"bso/{run}/robot/03/out", congestion_control=block)
            # A put before the publisher knows of the world's subscriber is dropped at the
            # source (seen: 81 of 90 counted under load); wait for the match first.
            wait_until(lambda: all(p.matching_status.matching for p in (pub, pub50, odd)),
                       30, "the world's subscriber to match the hostile publishers")
            for _ in range(10):
                for b in [*bad, far_tick, encode(half_relay)]:
                    pub.put(b)
                    sent += 1
                pub50.put(encode(foreign))
                odd.put(encode(outbox_message({**far, "tick": 2})))
                sent += 2
                time.sleep(0.02)
            pub50.undeclare()
            odd.undeclare()
            assert world.poll() is None, "the run ended before the burst was out: no verdict"
            assert world.wait(timeout=120) == 0
            assert robots.wait(timeout=30) == 0
        finally:
            pub.undeclare()
            stop([world, robots])
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ["messages"]["invalid"] == sent, summ["messages"]
    ref = run_inprocess(spec_for(n, steps, 3), None)
    assert max_pose_diff(summ["final_poses"], ref["final_poses"]) <= 1e-9  # unharmed


def test_spawn_bad_input_one_line() -> None:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--rate", "-3"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_sigkill_of_launcher_takes_children(tmp_path: Path) -> None:
    p = start("launcher.cli", "spawn", "--no-record", "--n", "5", "--steps", "100000", "--out",
              str(tmp_path), "--quiet")
    try:
        wait_until(lambda: (tmp_path / "swarm.csv").exists(), 60, "the run to start")
        wait_until(lambda: len(descendants(p.pid)) == 7, 30, "world, zygote and 5 robots")
        kids = descendants(p.pid)
        p.kill()
        p.wait()
        wait_until(lambda: not any(alive(k) for k in kids), 10, "children to die")
    finally:
        stop([p])


def ticks_on_disk(swarm_csv: Path) -> int:
    """Ticks the world has written to swarm.csv (whole rows, one per tick, after a header)."""
    try:
        return max(0, swarm_csv.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def test_ctrl_c_stops_everything_cleanly(tmp_path: Path) -> None:
    import signal

    p = start("launcher.cli", "spawn", "--no-record", "--n", "5", "--steps", "100000", "--out",
              str(tmp_path), "--quiet")
    try:
        # swarm.csv is written whole rows a tick at a time: a second line is a tick done
        wait_until(lambda: ticks_on_disk(tmp_path / "swarm.csv") >= 5, 60, "some ticks")
        wait_until(lambda: len(descendants(p.pid)) == 7, 30, "world, zygote and 5 robots")
        kids = descendants(p.pid)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 130
        assert not any(alive(k) for k in kids)
        s = json.loads((tmp_path / "summary.json").read_text())
        assert s["interrupted"] and s["steps"] > 0
    finally:
        stop([p])


def test_two_runs_at_once_do_not_meet(tmp_path: Path) -> None:
    ps = [start("launcher.cli", "spawn", "--no-record", "--n", "3", "--steps", "300", "--seed",
                str(i), "--out", str(tmp_path / str(i)), "--quiet") for i in (1, 2)]
    try:
        assert [p.wait(timeout=120) for p in ps] == [0, 0]
    finally:
        stop(ps)
    for i in (1, 2):
        s = json.loads((tmp_path / str(i) / "summary.json").read_text())
        m = s["messages"]
        assert m["delivered"] == m["sent"] == 900 and m["invalid"] == m["late"] == 0
        ref = run_inprocess(spec_for(3, 300, i), None)
        assert s["final_poses"] == ref["final_poses"]


def test_realtime_mode_ticks_on_the_wall_clock(tmp_path: Path) -> None:
    rc, s = spawn(tmp_path, "--n", "3", "--steps", "30", "--rate", "10")
    assert rc == 0 and s["clock"] == "realtime 10.0 Hz" and s["steps"] == 30
    assert s["timing"]["wall_s"] >= 2.5  # 30 ticks at 10 Hz: 3 s, never sooner
    m = s["messages"]
    assert m["sent"] == 3 * 30 and m["delivered"] + m["missed"] == m["sent"]
    # how close to 3 s and how few late ticks depends on the machine's load: reported, not
    # asserted (scripts/bench.py measures real-time late ticks)
    print(f"realtime 10 Hz: {s['timing']['wall_s']:.2f} s wall, {m['late_ticks']} late ticks, "
          f"{m['delivered']} of 90 outboxes on time")


def test_robot_killed_mid_run_world_goes_on_launcher_exits_1(tmp_path: Path) -> None:
    import os
    import signal

    p = start("launcher.cli", "spawn", "--no-record", "--n", "5", "--steps", "600", "--out",
              str(tmp_path), "--quiet")
    try:
        wait_until(lambda: len(descendants(p.pid)) == 7, 30, "world, zygote and 5 robots")
        zygote = next(k for k in descendants(p.pid)
                      if b"agents.zygote" in Path(f"/proc/{k}/cmdline").read_bytes()
                      and len(descendants(k)) == 5)
        victim = sorted(descendants(zygote))[3]
        csv = tmp_path / "swarm.csv"
        wait_until(lambda: csv.exists() and csv.stat().st_size > 2000, 30, "some ticks")
        os.kill(victim, signal.SIGKILL)
        assert p.wait(timeout=120) == 1  # the run finished, and says a robot died
    finally:
        stop([p])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["steps"] == 600 and not s["interrupted"]
    assert any(e["event"] == "down" for e in s["liveliness_events"])
    dead = [q for q in s["processes"] if q["pid"] == victim]
    assert dead and dead[0].get("signal") == "SIGKILL"
    assert s["unexpected_exits"]
    assert s["messages"]["delivered"] < 5 * 600  # the victim stopped answering
    rid = dead[0]["id"]  # gone from the final V as from the final untracked count
    assert not any(f"robot {rid} " in p for p in s["v_problems"]), s["v_problems"]
    assert s["valid_v"] == (not s["v_problems"])


def test_spawn_without_fork_server_gives_the_same_run(tmp_path: Path) -> None:
    rc, s = spawn(tmp_path, "--n", "3", "--steps", "200", "--seed", "5", "--no-zygote")
    assert rc == 0 and len(s["processes"]) == 4
    assert s["final_poses"] == run_inprocess(spec_for(3, 200, 5), None)["final_poses"]


def test_idle_robot_stays_while_the_world_talks() -> None:
    """A robot the world does not serve (one not arrived yet) stays while the world's
    status goes on, and leaves on its --idle-timeout once the world falls silent."""
    with router() as (s, ep):
        spec = Path(tempfile.mkdtemp()) / "spec.json"
        spec_for(3, 100, 1).save(spec)
        robot = start("agents.node", "--id", "2", "--run", "idle", "--connect", ep, "--spec",
                      str(spec), "--idle-timeout", "1.0", stderr=subprocess.PIPE, text=True)
        try:
            pub = s.declare_publisher(keys.world_status("idle"))
            t0 = time.monotonic()
            while time.monotonic() - t0 < 3.0:  # 3 idle-timeouts of progress, no inbox
                pub.put(encode_status("progress", step=1, steps=10, sim_time_s=0.1,
                                      mean_error_m=None, ticks_per_s=10.0, late_ticks=0))
                time.sleep(0.2)
                assert robot.poll() is None, "left although the world was talking"
            assert robot.wait(timeout=60) == 3  # leaves once the world is silent 1.0 s
            assert "no inbox for 1.0 s" in robot.stderr.read()
            pub.undeclare()
        finally:
            stop([robot])
