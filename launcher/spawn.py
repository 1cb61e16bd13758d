"""`launcher spawn`: a whole run as real processes, supervised.

The launcher opens the embedded Zenoh router (tcp/127.0.0.1, a free port, scouting off), starts
the world process and one process per robot (subprocess: fork+exec, never a bare fork after
importing zenoh), shows the world's progress, and ends every child it started: at the end,
on Ctrl-C, or when a process dies unexpectedly. Children also die with it on SIGKILL (Linux
parent-death signal). The supervisor is a small state machine (`Phase`).
"""

from __future__ import annotations

import enum
import json
import os
import queue
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from launcher.progress import Progress

STOP_GRACE_S = 5.0


class Phase(enum.Enum):
    STARTING = "starting"
    RUNNING = "running"
    STOPPING = "stopping"
    DONE = "done"


ALLOWED = {
    Phase.STARTING: {Phase.RUNNING, Phase.STOPPING},
    Phase.RUNNING: {Phase.STOPPING},
    Phase.STOPPING: {Phase.DONE},
    Phase.DONE: set(),
}


@dataclass
class Child:
    role: str  # "world" or "robot"
    rid: int | None
    proc: subprocess.Popen  # type: ignore[type-arg]
    stopped_by_us: bool = False

    def describe(self) -> dict[str, Any]:
        rc = self.proc.returncode
        d: dict[str, Any] = {"role": self.role, "pid": self.proc.pid}
        if self.rid is not None:
            d["id"] = self.rid
        if rc is None:
            d["exit"] = None
        elif rc < 0:
            d["signal"] = signal.Signals(-rc).name
        else:
            d["exit_code"] = rc
        return d


@dataclass
class SpawnConfig:
    n: int
    steps: int
    seed: int
    out: Path
    route: str = "straight"
    behaviour: str = "formation"
    tuning: str = "bso"
    rate_hz: float | None = None
    quiet: bool = False
    extra_env: dict[str, str] = field(default_factory=dict)


class Supervisor:
    def __init__(self, cfg: SpawnConfig) -> None:
        self.cfg = cfg
        self.phase = Phase.STARTING
        self.children: list[Child] = []
        self.run_id = f"r{os.getpid()}{secrets.token_hex(3)}"
        self.status: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self.unexpected: list[str] = []

    def to(self, phase: Phase) -> None:
        if phase not in ALLOWED[self.phase]:
            raise RuntimeError(f"supervisor: {self.phase.value} -> {phase.value} not allowed")
        self.phase = phase

    def _common_args(self, endpoint: str) -> list[str]:
        c = self.cfg
        return ["--run", self.run_id, "--connect", endpoint, "--seed", str(c.seed),
                "--route", c.route, "--behaviour", c.behaviour, "--tuning", c.tuning,
                "--parent-pid", str(os.getpid())]

    def _start(self, role: str, rid: int | None, argv: list[str]) -> None:
        env = {**os.environ, **self.cfg.extra_env, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen([sys.executable, "-m", *argv], env=env, stdin=subprocess.DEVNULL)
        self.children.append(Child(role, rid, proc))

    def start_all(self, endpoint: str) -> None:
        c = self.cfg
        world = ["world.node", *self._common_args(endpoint), "--n", str(c.n), "--steps",
                 str(c.steps), "--out", str(c.out)]
        if c.rate_hz is not None:
            world += ["--rate", str(c.rate_hz)]
        self._start("world", None, world)
        for i in range(c.n):
            self._start("robot", i, ["agents.node", "--id", str(i), *self._common_args(endpoint)])

    def world(self) -> Child:
        return self.children[0]

    def check_children(self) -> None:
        for ch in self.children:
            rc = ch.proc.poll()
            if rc is not None and rc != 0 and not ch.stopped_by_us and ch.role == "robot":
                msg = f"robot {ch.rid} (pid {ch.proc.pid}) ended with {rc}"
                if msg not in self.unexpected:
                    self.unexpected.append(msg)
                    print(f"launcher: {msg}", file=sys.stderr)

    def stop_all(self) -> None:
        """Polite first (SIGTERM), then SIGKILL after the grace period: only our children."""
        for ch in self.children:
            if ch.proc.poll() is None:
                ch.stopped_by_us = True
                ch.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for ch in self.children:
            try:
                ch.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                ch.proc.kill()
                ch.proc.wait()


def spawn(cfg: SpawnConfig) -> int:
    """Run it all; returns the exit code of `launcher spawn`."""
    from wire import keys
    from wire.zsession import bound_endpoint, open_session, router_config

    sup = Supervisor(cfg)
    cfg.out.mkdir(parents=True, exist_ok=True)
    router = open_session(router_config())
    endpoint = bound_endpoint(router)
    sub = router.declare_subscriber(
        keys.world_status(sup.run_id), lambda s: sup.status.put(json.loads(s.payload.to_bytes())))
    bar = Progress(cfg.steps, "spawn", enabled=False if cfg.quiet else None)
    interrupted = False
    t0 = time.monotonic()
    try:
        sup.start_all(endpoint)
        sup.to(Phase.RUNNING)
        while sup.world().proc.poll() is None:
            try:
                st = sup.status.get(timeout=0.2)
            except queue.Empty:
                sup.check_children()
                continue
            if st["event"] == "progress":
                err = st["mean_error_m"]
                bar.update(st["step"], f"t {st['sim_time_s']:.1f} s, err "
                           f"{'-' if err is None else f'{err:.3f}'} m, "
                           f"{st['ticks_per_s']:.0f} ticks/s")
            elif st["event"] == "ready" and not cfg.quiet:
                print(f"launcher: {cfg.n} robots ready in {st['ready_s']:.2f} s",
                      file=sys.stderr)
    except KeyboardInterrupt:
        interrupted = True
        print("\nlauncher: interrupted, stopping every process", file=sys.stderr)
    finally:
        bar.close()
        sup.to(Phase.STOPPING)
        world_rc = sup.world().proc.wait() if not interrupted else None
        sup.check_children()
        time.sleep(0.3)  # robots leave on the world's "done"
        sup.stop_all()
        sup.to(Phase.DONE)
        sub.undeclare()
        router.close()
    return _finish(sup, cfg, world_rc, interrupted, time.monotonic() - t0)


def _finish(sup: Supervisor, cfg: SpawnConfig, world_rc: int | None, interrupted: bool,
            wall_s: float) -> int:
    path = cfg.out / "summary.json"
    summary: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {
        "mode": "distributed", "n_robots": cfg.n, "steps": 0, "seed": cfg.seed}
    summary["processes"] = [ch.describe() for ch in sup.children]
    summary["unexpected_exits"] = sup.unexpected
    summary["launcher_wall_s"] = wall_s
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    if interrupted:
        return 130
    if world_rc != 0 or sup.unexpected:
        return 1
    err = summary.get("mean_error_m")
    print(f"mean error {err if err is None else round(err, 4)} m, convergence step "
          f"{summary.get('convergence_step')}, min separation "
          f"{summary.get('min_separation_m', float('nan')):.3f} m, valid V "
          f"{summary.get('valid_v')}, {summary['timing']['steps_per_s']:.0f} ticks/s")
    print(f"outputs in {cfg.out}/ (summary.json, swarm.csv, robots.csv)")
    return 0
