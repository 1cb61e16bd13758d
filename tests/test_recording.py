"""Rerun recordings of both engines, read back with rerun.chunk.RrdReader; crash safety."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from bus import alive, descendants, start, stop, wait_until
from hypothesis import given, settings
from hypothesis import strategies as st

from launcher.engine import run_inprocess
from model.spec import spec_for
from wire.messages import (
    WireError,
    decode_inbox,
    decode_outbox,
    decode_truth,
    encode,
    outbox_message,
    outbox_rows,
    truth_message,
)
from world.faults import Crash, Drop, FaultPlan, FaultRunner

pytestmark = [pytest.mark.timeout(120),
              pytest.mark.filterwarnings("ignore:RRD file has no footer")]

WORLD = {"/world/robots", "/world/trails", "/world/headings", "/world/follow", "/world/route",
         "/world/leader_range", "/world/strays", "/world/silent", "/world/inbox/0",
         "/world/inbox/1"}
SWARM = {"/swarm/mean_error_m", "/swarm/min_separation_m", "/swarm/untracked",
         "/swarm/leader", "/swarm/messages", "/swarm/ticks_per_s"}


def column(path: Path, entity: str, component: str) -> tuple[np.ndarray, list]:  # type: ignore[type-arg]
    """(steps, values) of one component of one entity, sorted by step."""
    from rerun.chunk import RrdReader

    steps, values = [], []
    for ch in RrdReader(str(path)).stream().filter(content=entity, has_timeline="step",
                                                     components=component):
        rb = ch.to_record_batch()
        steps.append(rb.column("step").to_numpy())
        values.extend(rb.column(component).to_pylist())
    if not steps:
        return np.zeros(0, dtype=np.int64), []
    t = np.concatenate(steps)
    order = np.argsort(t, kind="stable")
    return t[order], [values[i] for i in order]


def scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    t, v = column(path, entity, "Scalars:scalars")
    return t, np.array(v, dtype=float)


def entity_paths(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(str(path)).stream()}


def events(path: Path) -> list[tuple[int, str]]:
    """(step, text) of each event line; the text as logged starts with "#<step>  "."""
    t, text = column(path, "/events", "TextLog:text")
    out = []
    for k, s in zip(t, text, strict=True):
        line = s[0] if isinstance(s, list) else s
        head, _, body = line.partition("  ")
        assert head == f"#{k}", line
        out.append((int(k), body))
    return out


def held(t: np.ndarray, v: np.ndarray, steps: int) -> np.ndarray:
    """A series logged only where it changes, held forward to every step 0..steps-1."""
    assert t[0] == 0 and (np.diff(t) > 0).all()
    return v[np.searchsorted(t, np.arange(steps), side="right") - 1]


def csv_series(run_dir: Path, i: int, cols: list[str]) -> np.ndarray:
    """Robot i's columns of robots.csv, one row per step (blank: NaN)."""
    import csv

    with open(run_dir / "robots.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["id"] == str(i)]
    return np.array([[float(r[c]) if r[c] else math.nan for c in cols] for r in rows])


def check_recording(rrd: Path, s: dict, n: int, steps: int) -> None:  # type: ignore[type-arg]
    """Entity paths, every step on the `step` timeline, every robot's series, and the
    recorded errors against summary.json."""
    paths = entity_paths(rrd)
    assert WORLD | SWARM | {"/events", "/config"} <= paths
    t, _ = column(rrd, "/world/robots", "Points2D:positions")
    assert t.tolist() == list(range(steps))
    for i in range(n):
        t, v = scalars(rrd, f"/robots/{i}/cmd")
        assert t.tolist() == list(range(steps)) and v.shape == (steps, 2)
    errors = []  # followers: error every step it tracks someone, a gap by its first row
    for i in range(1, n):  # (NaN); gains and fitness where they change
        t, v = scalars(rrd, f"/robots/{i}/error")
        assert v.shape[1] == 4 and len(t) <= steps, i
        errors.append(full := held(t, v, steps))
        tracking = np.flatnonzero(~np.isnan(full).all(axis=1))
        assert set(tracking.tolist()) <= set(t.tolist()), i  # every number logged
        assert np.allclose(full[:, :3], csv_series(rrd.parent, i, ["ex", "ey", "eth"]),
                           equal_nan=True, atol=1e-9), i
        for name, cols in (("gains", [f"g{k}" for k in range(9)]), ("fitness",
                                                                    ["fbest", "fmean"])):
            t, v = scalars(rrd, f"/robots/{i}/{name}")
            assert len(t) < steps and v.shape[1] == len(cols), (i, name)
            assert np.allclose(held(t, v, steps), csv_series(rrd.parent, i, cols),
                               equal_nan=True), (i, name)
    t, err = scalars(rrd, "/swarm/mean_error_m")
    tail = err[t >= steps - 100, 0]
    assert math.isclose(float(np.nanmean(tail)), s["mean_error_m"], rel_tol=1e-9)
    per_robot = np.stack([e[:, 3] for e in errors])
    with warnings.catch_warnings():  # steps where nobody tracks: NaN in both
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.allclose(np.nanmean(per_robot, axis=0), err[:, 0], equal_nan=True)
    _, sep = scalars(rrd, "/swarm/min_separation_m")
    assert abs(sep.min() - s["min_separation_m"]) < 0.02  # the final poses are not a frame
    _, msgs = scalars(rrd, "/swarm/messages")
    assert msgs.shape == (steps, 3)
    pos = column(rrd, "/world/robots", "Points2D:positions")[1][-1]
    assert len(pos) == n


def test_inprocess_recording_holds_the_run(tmp_path: Path) -> None:
    n, steps = 5, 300
    s = run_inprocess(spec_for(n, steps, 1, record=True), tmp_path)
    rrd = tmp_path / "run.rrd"
    check_recording(rrd, s, n, steps)
    _, msgs = scalars(rrd, "/swarm/messages")
    assert (msgs == [n, 0, 0]).all()
    text = [e for _, e in events(rrd)]
    assert text[0].startswith("start:") and text[-1].startswith("end:")
    final = column(rrd, "/world/robots", "Points2D:positions")[1][-1]
    assert np.allclose(final[1], run_inprocess(spec_for(n, steps - 1, 1), None)[
        "final_poses"]["1"][:2], atol=1e-5)  # positions of the last frame are float32


def spawn(tmp: Path, *args: str) -> tuple[int, dict]:  # type: ignore[type-arg]
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--out", str(tmp),
                        "--quiet", *args], capture_output=True, text=True, timeout=120)
    return p.returncode, json.loads((tmp / "summary.json").read_text())


def test_spawn_recording_matches_summary(tmp_path: Path) -> None:
    n, steps = 5, 200
    rc, s = spawn(tmp_path, "--n", str(n), "--steps", str(steps), "--seed", "2")
    assert rc == 0
    rrd = tmp_path / "run.rrd"
    check_recording(rrd, s, n, steps)
    rec = [p for p in s["processes"] if p["role"] == "recorder"]
    assert len(rec) == 1 and rec[0]["exit_code"] == 0 and not alive(rec[0]["pid"])
    _, msgs = scalars(rrd, "/swarm/messages")
    assert msgs[:, 0].sum() == s["messages"]["delivered"] and msgs[:, 2].sum() == 0
    text = [e for _, e in events(rrd)]
    assert text[0].startswith("start:") and text[-1].startswith("end:")
    assert sum("up (on the bus)" in e for e in text) == n + 1  # robots and the world
    assert any("down (left the bus)" in e for e in text)
    assert any(e.startswith("launcher: 6 of 6 processes exited 0") for e in text)
    verify(rrd)
    chunks, unoptimized = chunk_stats(rrd)  # compacted as it closed
    assert not unoptimized and chunks < 100 + 10 * n, chunks  # static: ~4 a robot


def chunk_stats(rrd: Path) -> tuple[int, bool]:
    """(chunks, whether `rerun rrd stats` warns that the recording is unoptimized)."""
    p = subprocess.run(["rerun", "rrd", "stats", str(rrd)], capture_output=True, text=True,
                       timeout=60)
    out = p.stdout + p.stderr
    line = next(x for x in out.splitlines() if x.startswith("num_chunks ="))
    return int(line.split("=")[1].replace(" ", "").replace("\u202f", "")), \
        "unoptimized" in out


def verify(rrd: Path, footers: bool = True) -> None:
    cmd = ["rerun", "rrd", "verify", str(rrd)] + ([] if footers else ["--check-footers=false"])
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]


def wait_for_flushed_steps(rrd: Path, at_least: int, timeout: float,
                           entity: str = "/world/robots",
                           component: str = "Points2D:positions") -> None:
    """Until the file holds `at_least` steps of the map (read back while being written)."""
    def enough() -> bool:
        try:
            t, _ = column(rrd, entity, component)
        except Exception:  # noqa: BLE001 - a file being written may end mid-message
            return False
        return len(t) >= at_least
    wait_until(enough, timeout, f"{at_least} steps flushed to {rrd}")


def test_ctrl_c_leaves_a_complete_recording(tmp_path: Path) -> None:
    p = start("launcher.cli", "spawn", "--n", "4", "--steps", "100000", "--out",
              str(tmp_path), "--quiet")
    rrd = tmp_path / "run.rrd"
    try:
        wait_for_flushed_steps(rrd, 20, 60)
        kids = descendants(p.pid)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=60) == 130
        assert not any(alive(k) for k in kids)
    finally:
        stop([p])
    verify(rrd)  # footer written
    s = json.loads((tmp_path / "summary.json").read_text())
    t, _ = column(rrd, "/world/robots", "Points2D:positions")
    assert s["interrupted"] and t.tolist() == list(range(s["steps"]))  # every tick integrated
    assert events(rrd)[-1][1].startswith("interrupted:")


def test_sigkill_of_the_launcher_keeps_what_was_flushed(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    p = start("launcher.cli", "spawn", "--n", "4", "--steps", "100000", "--out",
              str(tmp_path), "--quiet")
    rrd = tmp_path / "run.rrd"
    try:
        # robot series are the last entities of a flush: the map alone may be on disk first
        wait_for_flushed_steps(rrd, 20, 60, "/robots/1/cmd", "Scalars:scalars")
        kids = descendants(p.pid)
        p.kill()
        p.wait()
        wait_until(lambda: not any(alive(k) for k in kids), 10, "children to die")
    finally:
        stop([p])
    verify(rrd, footers=False)  # no footer after SIGKILL, but every message is whole
    with pytest.warns(Warning, match="no footer"):
        RrdReader(str(rrd)).stream().collect()  # reads without error
    t, _ = column(rrd, "/world/robots", "Points2D:positions")
    assert len(t) >= 20 and t.tolist() == list(range(len(t)))  # a whole prefix of the run
    _, cmd = scalars(rrd, "/robots/1/cmd")
    assert len(cmd) >= 20
    t, _ = scalars(rrd, "/robots/1/error")  # a gap (tracking nobody) logged by its first row
    assert len(t) >= 1 and (np.diff(t) > 0).all()


def test_ctrl_c_of_simulate_closes_the_recording(tmp_path: Path) -> None:
    p = start("launcher.cli", "simulate", "--n", "5", "--steps", "100000", "--out",
              str(tmp_path), "--quiet")
    rrd = tmp_path / "run.rrd"
    try:
        wait_for_flushed_steps(rrd, 20, 60)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 130
    finally:
        stop([p])
    verify(rrd)
    assert events(rrd)[-1][1].startswith("interrupted at step")


def test_summary_events_reach_the_log(tmp_path: Path) -> None:
    from world.recording import Recorder

    rec = Recorder(tmp_path / "r.rrd", "t", {"seed": 1}, 3, 0.1, [(0.0, 0.0)], 10.0)
    rec.close("end: test", {"events": [{"tick": 7, "text": "fault: robot 2 killed"},
                                       {"step": 9, "event": "election", "leader": 1}]})
    assert (7, "fault: robot 2 killed") in events(tmp_path / "r.rrd")
    assert (9, "event election, leader 1") in events(tmp_path / "r.rrd")


def test_view_without_a_display_prints_the_command(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    cmd = [sys.executable, "-m", "launcher.cli", "view", str(tmp_path)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    (tmp_path / "run.rrd").write_bytes(b"")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert p.returncode == 0 and f"rerun {tmp_path / 'run.rrd'}" in p.stdout


def good_truth(n: int = 3) -> bytes:
    out = {"id": 1, "seq": 1, "tick": 0, "cmd": [0.1, 0.0],
           "bc": {"role": "follower", "side": 1, "target": 0, "epoch": 2},
           "tel": {"e": None, "gains": [1.0] * 9, "fbest": 0.5, "fmean": None}}
    return truth_message(0, 0.0, np.zeros((n, 3)), {0, 1}, outbox_rows({1: out}),
                         [[1], [0], []], [0, 0, 0, 0, 0], 0.0)


def test_truth_round_trip() -> None:
    t = decode_truth(good_truth(), 3)
    assert t["det"] == [[1], [0], []] and t["rows"].shape == (1, 18)
    assert t["rows"][0, :4].tolist() == [1, 0, 1, 0] and math.isnan(t["rows"][0, 16])
    assert t["rows"][0, 17] == 2  # the epoch


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_malformed_truth_raises_wire_error_only(data: st.DataObject) -> None:
    raw = bytearray(good_truth())
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(1, len(raw)))
    try:
        decode_truth(bytes(raw[:cut]), 3)
    except WireError:
        pass


def leader_changes(ev: list[tuple[int, str]]) -> list[list]:  # type: ignore[type-arg]
    """[[step, [ids]], ...] from the "robot i leads, epoch e" lines (LeaderLog), as
    summary.json's leaders_over_time lists them (a new epoch of the same leader is no change)."""
    out: list[list] = []  # type: ignore[type-arg]
    for k, e in ev:
        if e != "no robot leads" and not (e.startswith("robot ") and " leads, epoch " in e):
            continue
        ids = [] if e == "no robot leads" else sorted(int(p.split()[1]) for p in e.split("; "))
        if not out or out[-1][1] != ids:
            out.append([k, ids])
    return out


def test_faults_and_leaders_in_the_inprocess_recording(tmp_path: Path) -> None:
    """Each fault once at its step (summary.json lists them again), who leads as the
    summary says, and the crashed leader still on the map, standing still."""
    plan = FaultPlan((Crash(150, "leader"), Drop(0, 0.3)))
    s = run_inprocess(spec_for(7, 400, 1, record=True, faults=plan), tmp_path)
    ev = events(tmp_path / "run.rrd")
    assert [(k, e.split(" (")[0]) for k, e in ev if e.startswith("fault ")] == [
        (0, "fault drop at step 0"), (150, "fault crash robots [0] at step 150")]
    assert [e["step"] for e in s["events"]] == [0, 150]
    assert (0, "robot 0 leads, epoch 0") in ev
    assert leader_changes(ev) == s["leaders_over_time"]
    assert len(s["leaders_over_time"]) >= 3  # robot 0, nobody, a new leader
    _, pos = column(tmp_path / "run.rrd", "/world/robots", "Points2D:positions")
    assert len(pos) == 400 and all(len(p) == 7 for p in pos)
    assert pos[151][0] == pos[-1][0] != pos[149][0]


def test_inbox_ids_are_the_broadcasts_heard() -> None:
    """World.inbox_ids (the recording's inbox lines) lists exactly the broadcasts each inbox
    carries, on the plain path and on the fault path (drops), where some detected robots go
    unheard."""
    from agents.robot import Robot, RobotConfig
    from world.world import World, WorldConfig

    for plan in (FaultPlan(), FaultPlan((Drop(0, 0.5),))):
        world = World(WorldConfig(7), 3)
        FaultRunner(plan, world, 3, 0)
        robots = {i: Robot(i, RobotConfig(), 3, leader=i == 0) for i in world.ids}
        heard = detected = 0
        for _ in range(20):
            outs = {}
            for i, data in world.inbox_bytes().items():
                inbox = decode_inbox(data, expect_to=i)
                assert world.inbox_ids[i] == [j for j, _ in inbox["bc"]]
                heard, detected = heard + len(inbox["bc"]), detected + len(inbox["det"])
                outs[i] = decode_outbox(encode(outbox_message(robots[i].step(inbox))), i)
            world.apply(outs)
        assert heard > 0 and (heard < 0.7 * detected if plan else heard > 0.9 * detected)


def test_recorder_counts_and_drops_bad_ticks() -> None:
    from world.recorder import TickLog

    frames = []

    class Sink:
        def add(self, f: object) -> None:
            frames.append(f)

    log = TickLog(Sink(), 3, 1.0)
    for b in (b"\x00junk", good_truth(4), good_truth(), time.__name__.encode()):
        log.on_tick(b)
    assert log.invalid == 3 and log.ticks == 1 and frames[0].role.tolist() == [4, 1, 4]


def test_robots_and_world_never_import_rerun() -> None:
    """Importing rerun costs ~93 MiB: only the recorder (and launcher view) may."""
    code = ("import sys, agents.node, agents.zygote, world.node, launcher.cli, launcher.spawn; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rerun'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]"


def test_file_server_serves_the_files_named_with_cors(tmp_path: Path) -> None:
    import urllib.error
    import urllib.request

    from launcher.webview import serve_files

    (tmp_path / "run.rrd").write_bytes(b"RRF2 data")
    (tmp_path / "secret.txt").write_text("not served")
    srv = serve_files([tmp_path / "run.rrd"])
    try:
        with urllib.request.urlopen(srv.urls[0], timeout=10) as r:
            assert r.read() == b"RRF2 data"
            assert r.headers["Access-Control-Allow-Origin"] == "*"
        base = srv.urls[0].rsplit("/", 1)[0]
        for name in ("secret.txt", "../run.rrd", ""):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(f"{base}/{name}", timeout=10)
            assert e.value.code == 404
    finally:
        srv.close()


def test_view_web_serves_the_viewer_and_the_file(tmp_path: Path) -> None:
    """`launcher view --web`: the web viewer page on its port, the file over HTTP from the
    launcher; Ctrl-C ends both."""
    import re
    import socket
    import urllib.request

    from world.recording import Recorder

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rec = Recorder(tmp_path / "run.rrd", "t", {"seed": 1}, 3, 0.1, [(0.0, 0.0)], 10.0)
    rec.close("end: test")
    env = {**os.environ, "BROWSER": "true"}  # no browser opened
    p = subprocess.Popen([sys.executable, "-m", "launcher.cli", "view", "--web", "--web-port",
                          str(port), str(tmp_path)], stdout=subprocess.PIPE, text=True, env=env,
                         start_new_session=True,  # SIGINT at its default (a background
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # shell starts children with it ignored)
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
        m = re.search(r"the file at (http://\S+);", line)
        assert m is not None, line
        with urllib.request.urlopen(m.group(1), timeout=10) as r:
            assert r.read() == (tmp_path / "run.rrd").read_bytes()
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
                    assert b"re_viewer" in r.read()
                break
            except OSError:
                assert time.monotonic() < deadline, "the web viewer did not come up"
                time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
