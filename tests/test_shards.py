"""World shards (docs/scaling.md): the cell rule, K shards equal to one world whatever K
(in one process on a dict for a bus, then as real processes over Zenoh), robots crossing
borders, faults and elections, a shard that dies. The N = 201 run of the issue and the
four-host run are by hand: scripts/bench_shards.py, BSO_SHARDS_MESH=1 tests/test_shards_mesh.py."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bus import alive, descendants, wait_until
from shardsim import run_sharded

from launcher.engine import run_inprocess
from model.faultplan import Crash, Drop, FaultPlan, Latency, Partition
from model.spec import RunSpec, SpecError, spec_for
from world.sharding import ShardMap, balanced_map

pytestmark = pytest.mark.timeout(300)


def sharded(spec: RunSpec, **kw: Any) -> RunSpec:
    return dataclasses.replace(spec, processes=dataclasses.replace(spec.processes, **kw)).check()


# -- the rule ---------------------------------------------------------------------------------
def test_near_lists_exactly_the_shards_owning_a_cell_within_h() -> None:
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-20, 20, (300, 2)), np.zeros(300)])
    for blocks, cell, h in ((1, 10.0, 1), (5, 1.0, 3), (3, 0.5, 2), (0, 0.5, 1), (0, 1.0, 0)):
        m = balanced_map(poses, np.ones(300, dtype=bool), 4, cell, blocks)
        xy = rng.uniform(-25, 25, (200, 2))
        got = m.near(xy, h)
        c = m.cell_m  # halved where the swarm is crowded
        for p, row in zip(xy, got, strict=True):
            cells = [(p + c * np.array([dx, dy])) for dx in range(-h, h + 1)
                     for dy in range(-h, h + 1)]
            want = set(m.owner(np.array(cells)).tolist())
            assert set(np.flatnonzero(row).tolist()) == want


def test_balanced_map_splits_a_bunched_swarm_evenly() -> None:
    """51 robots in a 25 m V sit in a handful of 10 m cells (a static grid gives one shard
    nearly all of them): the cut by counts, on cells halved where they are crowded, gives
    each of 4 shards about a quarter."""
    spec = spec_for(51, 250, 1)
    s = run_inprocess(spec, None)
    poses = np.array([s["final_poses"][str(i)] for i in range(51)])
    cells = np.unique(np.floor(poses[:, :2] / 10.0), axis=0)
    assert len(cells) <= 12
    m = balanced_map(poses, np.ones(51, dtype=bool), 4, 10.0)
    counts = np.bincount(m.owner(poses[:, :2]), minlength=4)
    assert counts.sum() == 51 and counts.min() >= 10 and counts.max() <= 15, counts
    assert m.cell_m < 10.0
    static = ShardMap(4, 10.0, 0, ())  # no cut: everything in shard 0
    assert np.bincount(static.owner(poses[:, :2]), minlength=4).tolist() == [51, 0, 0, 0]


def test_bad_shard_options_are_one_line() -> None:
    for kw, words in (({"shards": 0}, "processes.shards"), ({"shards": 65}, "processes.shards"),
                      ({"shard_cell_m": 0.0}, "shard_cell_m"),
                      ({"rebalance_every": -1}, "rebalance_every")):
        with pytest.raises(SpecError, match=words):
            sharded(spec_for(5, 10, 1), **kw)
    with pytest.raises(SpecError, match="lockstep only"):
        sharded(spec_for(5, 10, 1, rate_hz=10.0), shards=2)
    from model.faultplan import Noise

    noisy = spec_for(5, 10, 1, faults=FaultPlan((Noise(step=0, range_m=0.1),)))
    with pytest.raises(SpecError, match="sensor noise"):
        sharded(noisy, shards=2)
    from model.faultplan import Actuation, Dropout

    for fault, what in ((Dropout(step=0, p=0.1), "detection dropout"),
                        (Actuation(step=0, v_rel=0.1), "wheel slip")):
        with pytest.raises(SpecError, match=what):
            sharded(spec_for(5, 10, 1, faults=FaultPlan((fault,))), shards=2)
    for bad in ("0", "65", "x"):
        p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--shards", bad],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--shards" in p.stderr


def test_spec_round_trips_the_shard_options(tmp_path: Path) -> None:
    spec = sharded(spec_for(7, 10, 2), shards=3, shard_cell_m=0.5, rebalance_every=7,
                   shard_blocks=4)
    spec.save(tmp_path / "s.json")
    assert RunSpec.load(tmp_path / "s.json") == spec
    assert spec.describe() == spec_for(7, 10, 2).describe()  # no effect on results


# -- K shards in one process (the logic, on a dict for a bus) ----------------------------------
@pytest.mark.parametrize("k", [2, 4])
def test_shards_in_one_process_equal_one_world(k: int) -> None:
    spec = spec_for(31, 200, 2)
    ref = run_inprocess(spec, None)
    s, sh = run_sharded(sharded(spec, shards=k))
    assert s["final_poses"] == ref["final_poses"]
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0


def test_tiny_cells_every_robot_changes_shard_many_times() -> None:
    """A checkerboard of 0.5 m cells over 3 shards: every robot is handed over each time
    it crosses a cell border, over and over, and the run is the one world's to the bit."""
    spec = spec_for(21, 300, 1)
    ref = run_inprocess(spec, None)
    s, sh = run_sharded(sharded(spec, shards=3, shard_cell_m=0.5, shard_blocks=0))
    assert s["final_poses"] == ref["final_poses"]
    assert sh["robots_handed_over"] == 21 and sh["handovers_per_robot_min"] >= 10
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0


def test_recut_cells_hand_robots_over_too() -> None:
    """0.5 m cells in 8 runs per shard, re-cut every 5 ticks: handovers by motion and by
    the re-cuts (announced ahead), equal to one world."""
    spec = spec_for(21, 150, 2)
    ref = run_inprocess(spec, None)
    s, sh = run_sharded(sharded(spec, shards=3, shard_cell_m=0.5, shard_blocks=8,
                                rebalance_every=5))
    assert s["final_poses"] == ref["final_poses"]
    assert sh["crossings"] > 0 and sh["rebalanced"] > 0 and sh["rebalances"] > 10
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0


FAULTS = FaultPlan((Crash(step=150, ids="leader"), Drop(step=20, p=0.1, until=120),
                    Latency(step=60, ticks=1, jitter=1, until=140),
                    Partition(step=200, groups=(tuple(range(10)), tuple(range(10, 21))),
                              until=260)))


def test_shards_with_faults_and_an_election_equal_one_world() -> None:
    """Broadcasts lost, delayed and cut by a partition; the leader crashes and robot 20 is
    elected; 1 m cells so robots cross borders throughout: equal to one world."""
    spec = spec_for(21, 300, 3, faults=FAULTS)
    ref = run_inprocess(spec, None)
    s, sh = run_sharded(sharded(spec, shards=3, shard_cell_m=1.0, shard_blocks=3,
                                rebalance_every=9))
    assert s["final_poses"] == ref["final_poses"]
    assert s["links"] == ref["links"] and s["links"]["dropped"] > 0
    assert s["leaders_over_time"] == ref["leaders_over_time"] and ref["leader_id_final"] != 0
    assert sh["crossings"] > 0 and sh["pose_mismatch"] == 0


def test_shards_with_arrivals_removals_pauses_and_restarts_equal_one_world() -> None:
    """Robots set down mid-run (placed by the world, taken by whichever shard owns the
    spot), a body removed, a pause, a crash and a restart, on a checkerboard of 0.5 m."""
    from model.faultplan import Arrive, Pause, Restart

    plan = FaultPlan((Arrive(step=40, ids=(19, 20)), Crash(step=60, ids=(5,), remove=True),
                      Pause(step=70, ids=(7,), until=90), Crash(step=80, ids=(9,)),
                      Restart(step=120, ids=(9,))))
    spec = spec_for(21, 200, 4, faults=plan)
    ref = run_inprocess(spec, None)
    s, sh = run_sharded(sharded(spec, shards=3, shard_cell_m=0.5, shard_blocks=0))
    assert s["final_poses"] == ref["final_poses"] and s["bodies"] == ref["bodies"]
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0


# -- real processes over Zenoh -----------------------------------------------------------------
def spawn(out: Path, *args: str, timeout: float = 240) -> tuple[int, dict[str, Any], str]:
    p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--quiet", "--out",
                        str(out), *args], capture_output=True, text=True, timeout=timeout)
    return p.returncode, json.loads((out / "summary.json").read_text()), p.stderr


def test_spawn_with_shards_equals_simulate(tmp_path: Path) -> None:
    rc, s, err = spawn(tmp_path / "run", "--n", "41", "--steps", "150", "--seed", "1",
                       "--shards", "3", "--no-record", "--rebalance-every", "20")
    assert rc == 0, err[-2000:]
    ref = run_inprocess(spec_for(41, 150, 1), None)
    assert s["final_poses"] == ref["final_poses"]
    sh = s["sharding"]
    assert sh["crossings"] + sh["rebalanced"] > 0
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0
    assert s["messages"]["delivered"] == 41 * 150 and s["messages"]["missed"] == 0
    assert s["messages"]["invalid"] == 0  # an old owner stops listening before a handover
    shards = [q for q in s["processes"] if q["role"] == "shard"]
    assert sorted(q["id"] for q in shards) == [0, 1, 2]
    assert all(q.get("exit_code") == 0 for q in shards)


def test_spawn_with_shards_and_faults_equals_simulate(tmp_path: Path) -> None:
    rc, s, err = spawn(tmp_path / "run", "--n", "21", "--steps", "200", "--seed", "3",
                       "--shards", "2", "--shard-cell", "2", "--rebalance-every", "10",
                       "--kill-leader-at", "150", "--drop", "0.1", "--no-record")
    assert rc == 0, err[-2000:]
    spec = RunSpec.load(tmp_path / "run" / "spec.json")
    ref = run_inprocess(sharded(spec, shards=1), None)
    assert s["final_poses"] == ref["final_poses"]
    assert s["links"] == ref["links"] and s["links"]["dropped"] > 0
    assert s["leaders_over_time"] == ref["leaders_over_time"] and s["leader_id_final"] != 0
    assert s["sharding"]["crossings"] > 0


def shard_pid(launcher: int, sid: int) -> int | None:
    for pid in descendants(launcher):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"world.shard" in cmd and cmd[cmd.index(b"--shard") + 1] == str(sid).encode():
            return pid
    return None


def test_a_killed_shard_ends_the_run_cleanly(tmp_path: Path) -> None:
    """SIGKILL of shard 1 mid-run: the world ends the run at that tick, the summary says
    so, the recording is whole and readable, no process is left."""
    from test_recording import events, scalars, verify

    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "launcher.cli", "spawn", "--n", "11",
                          "--steps", "5000", "--shards", "2", "--out", str(out), "--quiet"],
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: (out / "swarm.csv").exists()
                   and len((out / "swarm.csv").read_bytes().splitlines()) > 60, 120,
                   "60 ticks on disk")
        pid = shard_pid(p.pid, 1)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 1, err[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["shard_failure"]["shards"] == [1] and s["interrupted"]
    assert "shard [1] failed" in s["end"]["reason"] and "shard [1] failed" in err
    assert 60 <= s["steps"] < 5000
    killed = [q for q in s["processes"] if q["role"] == "shard" and q["id"] == 1]
    assert killed and killed[0].get("signal") == "SIGKILL"
    assert not any(alive(q["pid"]) for q in s["processes"])
    verify(out / "run.rrd")
    t, _ = scalars(out / "run.rrd", "/swarm/mean_error_m")
    assert len(t) and t.max() >= s["steps"] - 2
    assert any("world shard 1 down" in text for _, text in events(out / "run.rrd"))


def test_shard_messages_and_keys() -> None:
    from wire import keys
    from wire.messages import WireError
    from wire.shardmsg import decode_shard, encode_shard

    ctl = {"tick": 3, "off": [1, 2], "place": {"4": [1.0, 2.0, 0.5]}}
    assert decode_shard(encode_shard("ctl", ctl), "ctl")["place"] == ctl["place"]
    halo = {"tick": 4, "from": 1, "ids": [5], "poses": [[0.1, 0.2, 0.3]], "bc": [None]}
    assert decode_shard(encode_shard("halo", halo), "halo")["poses"] == halo["poses"]
    for data, kind in ((b"\x93junk", "ctl"), (encode_shard("ctl", ctl), "halo"),
                       (encode_shard("halo", {**halo, "bc": []}), "halo"),
                       (encode_shard("ctl", {**ctl, "tick": -1}), "ctl")):
        with pytest.raises(WireError):
            decode_shard(data, kind)
    assert keys.shard_id_of(keys.shard_halo("R", 2, 0), "R") == 2
    assert keys.shard_id_of(keys.alive_shard("R", 3), "R") == 3
    assert keys.shard_id_of("bso/R/shard/03/report") is None
    assert keys.robot_id_of(keys.alive_shard("R", 3)) is None
