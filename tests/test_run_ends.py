"""Every end of a run gives a summary that says what happened (issue: one run spec and one
tick loop, the defects found when the product was tried as a new user would): a world
SIGKILLed mid-run, an unusable --out, an --n beyond what starts, and any N the CLI takes."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bus import alive, descendants, wait_until

from world import placement
from world.sensing import is_connected

pytestmark = pytest.mark.timeout(240)


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "launcher.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        return list(csv.reader(f))


def world_pid(launcher: int) -> int | None:
    for pid in descendants(launcher):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"world.node" in cmd:
            return pid
    return None


def test_world_killed_mid_run_gives_an_honest_summary_and_exit_1(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "launcher.cli", "spawn", "--n", "5", "--steps",
                          "5000", "--seed", "1", "--out", str(out), "--quiet"],
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: (out / "swarm.csv").exists()
                   and len((out / "swarm.csv").read_bytes().splitlines()) > 150, 90,
                   "150 ticks on disk")
        wpid = world_pid(p.pid)
        assert wpid is not None
        os.kill(wpid, signal.SIGKILL)
        _, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 1
    assert "the world process was killed by signal 9" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["end"]["ok"] is False and "killed by signal 9" in s["end"]["reason"]
    assert s["salvaged"] is True and 150 <= s["steps"] < 5000 and s["interrupted"]
    assert s["mean_error_m"] is not None and s["last_step"] == s["steps"] - 1
    world = [q for q in s["processes"] if q["role"] == "world"]
    assert world and world[0].get("signal") == "SIGKILL"
    robots = [q for q in s["processes"] if q["role"] == "robot"]
    assert len(robots) == 5 and all("exit_code" in q or "signal" in q for q in robots)
    for name, width in (("swarm.csv", 4), ("poses.csv", 5), ("robots.csv", 21)):
        got = rows(out / name)
        assert all(len(r) == width for r in got), name  # whole rows only
    assert not any(alive(q["pid"]) for q in s["processes"])


@pytest.mark.parametrize("kind", ["file", "under-file", "proc"])
def test_an_unusable_out_is_one_line_and_exit_2(kind: str, tmp_path: Path) -> None:
    f = tmp_path / "a-file"
    f.write_text("x")
    out = {"file": f, "under-file": f / "sub" / "dir", "proc": Path("/proc/bso-test")}[kind]
    before = sorted(tmp_path.rglob("*"))
    for cmd in ("simulate", "spawn"):
        p = cli(cmd, "--n", "3", "--steps", "5", "--out", str(out))
        assert p.returncode == 2, p.stderr
        assert p.stderr.count("\n") == 1 and "--out" in p.stderr and "Traceback" not in p.stderr
    assert sorted(tmp_path.rglob("*")) == before and f.read_text() == "x"


def test_n_beyond_the_limit_is_one_line() -> None:
    p = cli("simulate", "--n", "1001", "--steps", "1")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--n must be in [1, 1000]" \
        in p.stderr


@pytest.mark.parametrize("n", [53, 75, 101, 201, 501, 1000])
def test_any_n_starts_connected_and_apart(n: int) -> None:
    poses = placement.place(n, np.random.default_rng(7))
    assert is_connected(poses, 10.0)
    d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
    assert d[~np.eye(n, dtype=bool)].min() >= placement.MIN_START_GAP_M
    side = placement.area_for(n)
    assert (poses[:, :2] >= 0).all() and (poses[:, :2] <= side).all()
    assert tuple(poses[0, :2]) == placement.leader_start(n)


def test_the_papers_area_is_kept_up_to_52() -> None:
    for n in range(1, 53):
        assert placement.area_for(n) == max(30.0, float(n))
        assert placement.leader_start(n) == ((n - 1) / 2, (n - 1) / 2)
    assert placement.area_for(53) < 53  # denser beyond: an N x N square comes apart


def test_simulate_1000_robots_starts(tmp_path: Path) -> None:
    p = cli("simulate", "--n", "1000", "--steps", "2", "--no-record", "--quiet", "--out",
            str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert len(json.loads((tmp_path / "summary.json").read_text())["final_poses"]) == 1000
