"""Across network namespaces: router and world in one, robots in another, real TCP between.

Needs root and iproute2 (CI runs as root); skipped otherwise. The namespaces, the veth pair
and every process are created here and removed at the end.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from bus import in_ns, listening, sh, stop, wait_until

from launcher.engine import run_inprocess
from model.spec import spec_for

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                       reason="needs root and iproute2 to make network namespaces"),
]



@pytest.fixture
def two_hosts():  # type: ignore[no-untyped-def]
    tag = f"bso{os.getpid() % 100000}"
    a, b = f"{tag}a", f"{tag}b"
    sh("ip", "netns", "add", a)
    sh("ip", "netns", "add", b)
    try:
        sh("ip", "link", "add", f"{tag}va", "type", "veth", "peer", "name", f"{tag}vb")
        sh("ip", "link", "set", f"{tag}va", "netns", a)
        sh("ip", "link", "set", f"{tag}vb", "netns", b)
        sh("ip", "-n", a, "addr", "add", "10.231.0.1/30", "dev", f"{tag}va")
        sh("ip", "-n", b, "addr", "add", "10.231.0.2/30", "dev", f"{tag}vb")
        for ns, dev in ((a, f"{tag}va"), (b, f"{tag}vb")):
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield a, b, "10.231.0.1"
    finally:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        subprocess.run(["ip", "netns", "del", b], capture_output=True)




def test_world_and_robots_in_different_namespaces(two_hosts, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    a, b, host = two_hosts
    ep = f"tcp/{host}:7447"
    n, steps = 5, 300
    procs = [in_ns(a, "router", "--listen", ep, "--insecure")]
    try:
        wait_until(lambda: listening(a, 7447), 30, "the router to listen")
        spec = tmp_path / "run-spec.json"  # one spec file, copied to every host
        spec_for(n, steps, 4).save(spec)
        procs.append(in_ns(a, "world", "--run", "ns", "--connect", ep, "--spec", str(spec),
                           "--out", str(tmp_path), "--quiet", "--insecure"))
        procs.append(in_ns(b, "robots", "--run", "ns", "--connect", ep, "--ids",
                           f"0-{n - 1}", "--spec", str(spec), "--insecure"))
        assert procs[1].wait(timeout=120) == 0
        assert procs[2].wait(timeout=30) == 0
    finally:
        stop(procs)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["messages"]["delivered"] == n * steps
    ref = run_inprocess(spec_for(n, steps, 4), None)
    assert s["final_poses"] == ref["final_poses"]
