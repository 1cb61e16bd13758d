"""A run across four hosts, each with its own Zenoh router, the routers meshed router to
router: the world on host 0, a third of the robots on each of hosts 1-3 (network namespaces
as hosts, one bridge between them, real TCP). Final poses equal `launcher simulate`'s.

Needs root and iproute2; skipped otherwise. Every namespace, link and process made here is
removed at the end. `BSO_MESH_BENCH=1` also runs the ticks/s comparison of docs/protocol.md
("Running across machines"): the same layout with one router for all.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from bus import in_ns, listening, sh, stop, wait_until

from launcher.engine import run_inprocess
from model.spec import RunSpec, spec_for

pytestmark = [
    pytest.mark.timeout(600),
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                       reason="needs root and iproute2 to make network namespaces"),
]

PORT = 7447
SUBNET = "10.232.0"



@contextmanager
def lan(count: int) -> Iterator[list[tuple[str, str]]]:
    """`count` hosts (namespace, address) on one switch (a bridge in its own namespace)."""
    tag = f"bm{os.getpid() % 100000}"
    switch = f"{tag}sw"
    made = [switch]
    sh("ip", "netns", "add", switch)
    try:
        sh("ip", "-n", switch, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", switch, "link", "set", "br0", "up")
        hosts = []
        for i in range(count):
            ns, addr = f"{tag}h{i}", f"{SUBNET}.{i + 1}"
            sh("ip", "netns", "add", ns)
            made.append(ns)
            sh("ip", "-n", switch, "link", "add", f"p{i}", "type", "veth", "peer", "name",
               "eth0", "netns", ns)
            sh("ip", "-n", switch, "link", "set", f"p{i}", "master", "br0", "up")
            sh("ip", "-n", ns, "addr", "add", f"{addr}/24", "dev", "eth0")
            sh("ip", "-n", ns, "link", "set", "eth0", "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
            hosts.append((ns, addr))
        yield hosts
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)





def thirds(n: int) -> list[str]:
    cut = [0, n // 3, 2 * n // 3, n]
    return [f"{cut[k]}-{cut[k + 1] - 1}" for k in range(3)]


def run_layout(hosts: list[tuple[str, str]], spec: RunSpec, out: Path, mesh: bool,
               bus: Any = None, proto: str = "tcp") -> dict[str, Any]:
    """The world on hosts[0], robots in thirds on hosts[1:]; with `mesh` each host has its
    own router (robot routers connect to every router before them), else only hosts[0]
    has one and every robot connects to it. `bus(k, role)`: the security options of the
    process `role` (router, world, robots) on host k."""
    bus = bus or (lambda k, role: ())
    eps = [f"{proto}/{addr}:{PORT}" for _, addr in hosts]
    routed = hosts if mesh else hosts[:1]
    out.mkdir(parents=True, exist_ok=True)
    path = out / "run-spec.json"
    spec.save(path)
    procs = []
    try:
        for k, (ns, _) in enumerate(routed):
            links = [a for e in eps[:k] for a in ("--connect", e)]
            procs.append(in_ns(ns, "router", "--listen", eps[k], *links,
                               *bus(k, "router")))
        for ns, _ in routed:
            wait_until(lambda ns=ns: listening(ns, PORT), 30, f"the router in {ns}")
        world = in_ns(hosts[0][0], "world", "--run", "mesh", "--connect", eps[0], "--spec",
                      str(path), "--out", str(out), "--quiet", *bus(0, "world"))
        procs.append(world)
        robots = []
        for k, ids in enumerate(thirds(spec.n), start=1):
            ep = eps[k] if mesh else eps[0]
            robots.append(in_ns(hosts[k][0], "robots", "--run", "mesh", "--connect", ep,
                                "--ids", ids, "--spec", str(path),
                                *bus(k, "robots")))
        procs += robots
        assert world.wait(timeout=400) == 0
        for r in robots:
            assert r.wait(timeout=30) == 0
    finally:
        stop(procs)
    return dict(json.loads((out / "summary.json").read_text()))


def insecure(k: int, role: str) -> tuple[str, ...]:
    return ("--insecure",)


def test_meshed_routers_four_hosts(tmp_path: Path) -> None:
    """Mutual TLS between every process and its host's router and between routers (the
    default across hosts), the routers' ACL from the roster, subjects by common name."""
    n, steps = 51, 150
    spec = spec_for(n, steps, 4)
    pki = tmp_path / "pki"
    with lan(4) as hosts:
        subprocess.run([sys.executable, "-m", "launcher.cli", "pki", str(pki), "--n", str(n),
                        *(a for k, (_, addr) in enumerate(hosts)
                          for a in ("--host", f"h{k}={addr}"))], check=True)
        spec_file = tmp_path / "mesh" / "run-spec.json"

        def tls(k: int, role: str) -> tuple[str, ...]:
            extra = ("--name", f"h{k}", "--run", "mesh", "--spec", str(spec_file)) \
                if role == "router" else ()
            return ("--pki", str(pki), *extra)

        s = run_layout(hosts, spec, tmp_path / "mesh", mesh=True, bus=tls, proto="tls")
    assert s["messages"]["delivered"] == n * steps
    assert s["messages"]["missed"] == 0
    ref = run_inprocess(spec, None)
    assert s["final_poses"] == ref["final_poses"]


@pytest.mark.skipif(not os.environ.get("BSO_MESH_BENCH"), reason="benchmark: BSO_MESH_BENCH=1")
def test_bench_mesh_against_one_router(tmp_path: Path) -> None:
    """Ticks/s at N = 51, one router vs. four meshed, in one session (printed)."""
    rows = []
    with lan(4) as hosts:
        for noop in (True, False):
            spec = spec_for(51, 300, 4)
            if noop:
                from dataclasses import replace
                spec = replace(spec, processes=replace(spec.processes, noop=True)).check()
            for mesh in (False, True):
                s = run_layout(hosts, spec, tmp_path / f"b{len(rows)}", mesh=mesh, bus=insecure)
                rows.append((noop, mesh, s["timing"]["steps_per_s"]))
    for noop, mesh, rate in rows:
        print(f"BENCH noop={noop} mesh={mesh} ticks/s={rate:.1f}")
