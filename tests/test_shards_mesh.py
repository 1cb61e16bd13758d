"""A run of 1000 robots with 4 world shards across four hosts (network namespaces, one
bridge, real TCP, a Zenoh router per host meshed router to router): the world and shard 0
on host 0, shard s on host s, a quarter of the robots on each host. It runs to the end and
its final poses equal `launcher simulate`'s.

By hand (minutes on a loaded machine): `BSO_SHARDS_MESH=1 python3 -m pytest -q -s
tests/test_shards_mesh.py`; BSO_SHARDS_MESH_STEPS sets the ticks (default 100),
BSO_SHARDS_MESH_N the robots (default 1000). Needs
root and iproute2. Every namespace, link and process made here is removed at the end.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import pytest
from bus import in_ns, listening, stop, wait_until
from test_mesh import PORT, lan

from launcher.engine import run_inprocess
from model.spec import spec_for

pytestmark = [
    pytest.mark.timeout(3600),
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                       reason="needs root and iproute2 to make network namespaces"),
    pytest.mark.skipif(not os.environ.get("BSO_SHARDS_MESH"),
                       reason="by hand: BSO_SHARDS_MESH=1 (1000 robot processes)"),
]
HELPER = Path(__file__).resolve().parent / "zygote_robots.py"


def test_1000_robots_4_shards_4_hosts(tmp_path: Path) -> None:
    import subprocess

    n, k = int(os.environ.get("BSO_SHARDS_MESH_N", "1000")), 4
    steps = int(os.environ.get("BSO_SHARDS_MESH_STEPS", "100"))
    base = spec_for(n, steps, 1)
    spec = dataclasses.replace(base, processes=dataclasses.replace(base.processes,
                                                                   shards=k)).check()
    out = tmp_path / "run"
    out.mkdir()
    path = tmp_path / "run-spec.json"
    spec.save(path)
    procs: list[subprocess.Popen] = []  # type: ignore[type-arg]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    with lan(4) as hosts:
        eps = [f"tcp/{addr}:{PORT}" for _, addr in hosts]
        try:
            for h, (ns, _) in enumerate(hosts):
                links = [a for e in eps[:h] for a in ("--connect", e)]
                procs.append(in_ns(ns, "router", "--listen", eps[h], *links, "--insecure"))
            for ns, _ in hosts:
                wait_until(lambda ns=ns: listening(ns, PORT), 30, f"the router in {ns}")
            world = in_ns(hosts[0][0], "world", "--run", "mesh", "--connect", eps[0], "--spec",
                          str(path), "--out", str(out), "--quiet", "--insecure",
                          "--ready-timeout", "1200")
            procs.append(world)
            for s, (ns, _) in enumerate(hosts):
                procs.append(in_ns(ns, "shard", "--shard", str(s), "--run", "mesh",
                                   "--connect", eps[s], "--spec", str(path), "--insecure"))
            robots = []
            for h, (ns, _) in enumerate(hosts):
                lo, hi = h * n // 4, (h + 1) * n // 4 - 1
                robots.append(subprocess.Popen(
                    ["ip", "netns", "exec", ns, sys.executable, str(HELPER), "--run", "mesh",
                     "--connect", eps[h], "--spec", str(path), "--ids", f"{lo}-{hi}"],
                    env=env, stdin=subprocess.DEVNULL))
            procs += robots
            assert world.wait(timeout=3000) == 0
            for r in robots:
                assert r.wait(timeout=600) == 0
        finally:
            stop(procs)
    wall = time.monotonic() - t0
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == steps and not s["interrupted"]
    assert s["messages"]["delivered"] == n * steps and s["messages"]["missed"] == 0
    sh = s["sharding"]
    assert sh["ownership_mismatch"] == 0 and sh["pose_mismatch"] == 0
    ref = run_inprocess(base, None)
    assert s["final_poses"] == ref["final_poses"]
    print(f"MESH n={n} shards={k} steps={steps} wall_s={wall:.0f} "
          f"ticks_per_s={s['timing']['steps_per_s']:.2f} crossings={sh['crossings']} "
          f"rebalanced={sh['rebalanced']} per_shard={json.dumps(sh['per_shard'])}")
