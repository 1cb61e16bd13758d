"""Helpers for tests that run real processes over a real Zenoh router on loopback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from wire.zsession import bound_endpoint, open_session, router_config


@contextmanager
def router() -> Iterator[tuple[Any, str]]:
    """An embedded router on 127.0.0.1 at a free port: (session, endpoint)."""
    s = open_session(router_config())
    try:
        yield s, bound_endpoint(s)
    finally:
        s.close()


def _default_sigint() -> None:
    """In the child: SIGINT as a terminal would deliver it. A test suite started in the
    background of a non-interactive shell inherits SIGINT ignored, and the Ctrl-C tests then
    wait for a run that never hears its Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*argv: str, **kw: Any) -> subprocess.Popen:  # type: ignore[type-arg]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    kw.setdefault("preexec_fn", _default_sigint)
    return subprocess.Popen([sys.executable, "-m", *argv], env=env,
                            stdin=subprocess.DEVNULL, **kw)


def stop(procs: list[subprocess.Popen], timeout: float = 10.0) -> None:  # type: ignore[type-arg]
    """End the processes we started: SIGTERM, then SIGKILL; never anything else."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_until(pred: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (children, grandchildren...), from /proc."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().split(")")[-1].split()[1])
            except (FileNotFoundError, ProcessLookupError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.append(k)
            todo.append(k)
    return out


def run_world_and_robots(ep: str, run: str, n: int, steps: int, out: Path,  # type: ignore[no-untyped-def]
                         config_file: bool = False, world_args: tuple[str, ...] = ()):
    """A world process and one `launcher robots` process for ids 0..n-1 (seed 3) on ep, as
    on several machines: the world's options make the run spec, saved first to a file that
    every process reads (`--spec FILE`)."""
    from launcher.cli import build_parser, spec_from_args

    bus = ["--connect", ep]
    if config_file:  # a standard Zenoh JSON5 config instead of --connect
        cfg = out / "zenoh.json5"
        cfg.parent.mkdir(parents=True, exist_ok=True)
        cfg.write_text('{ mode: "client", connect: { endpoints: ["' + ep + '"] } }')
        bus = ["--zenoh-config", str(cfg)]
    args = build_parser().parse_args(["world", "--run", run, "--connect", ep, "--n", str(n),
                                      "--steps", str(steps), "--seed", "3", *world_args])
    spec_path = out.parent / f"{out.name}-spec.json"
    spec_path.parent.mkdir(parents=True, exist_ok=True)
    spec_from_args(args, "world").save(spec_path)
    world = start("launcher.cli", "world", "--run", run, *bus, "--spec", str(spec_path),
                  "--out", str(out), "--quiet")
    robots = start("launcher.cli", "robots", "--run", run, "--connect", ep, "--ids",
                   f"0-{n - 1}", "--spec", str(spec_path))
    return world, robots


# -- network namespaces as hosts (tests/test_netns.py, tests/test_mesh.py) -------------------
def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True)


def listening(ns: str, port: int) -> bool:
    """True once a TCP socket listens on `port` inside network namespace `ns`."""
    p = subprocess.run(["ip", "netns", "exec", ns, "ss", "-Hltn", f"sport = :{port}"],
                       capture_output=True, text=True)
    return p.returncode == 0 and bool(p.stdout.strip())


def in_ns(ns: str, *argv: str, **kw: Any) -> subprocess.Popen:  # type: ignore[type-arg]
    """`launcher ARGV` inside network namespace `ns`."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "launcher.cli",
                             *argv], env=env, stdin=subprocess.DEVNULL, **kw)
