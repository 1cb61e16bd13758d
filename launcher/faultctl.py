"""The launcher's half of fault injection: it carries out the world's process-level actions.

The world (world/node.py) applies the fault plan and, at the step, writes one JSON line per
action to a private pipe the launcher gave it: crash -> SIGKILL of the robot's process,
pause -> SIGSTOP, resume -> SIGCONT, restart -> a fresh robot process (a follower, fresh
state), badactor -> the bad-actor process (launcher/badactor.py) gets the burst to send.
The pipe is not on the bus, so no process on the bus can make the launcher signal anything.
Every action taken is logged (summary.json `fault_actions`); a robot killed by a planned
crash is not an unexpected exit.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from launcher.supervision import ChildEvent
from model.faultplan import FaultPlan

FAULT_EVENTS = {"crash": ChildEvent.CRASH, "pause": ChildEvent.PAUSE,
                "resume": ChildEvent.RESUME}


class FaultControl:
    def __init__(self, sup: Any, plan: FaultPlan, out: Path) -> None:
        self.sup = sup
        self.plan = plan
        self.out = out
        self.actions: list[dict[str, Any]] = []
        self.reports: list[dict[str, Any]] = []  # what the bad actor says it sent
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.read_fd: int | None = None
        self.write_fd: int | None = None
        self.badactor: subprocess.Popen | None = None  # type: ignore[type-arg]
        self.threads: list[threading.Thread] = []

    # -- set-up ----------------------------------------------------------------------------
    def world_args(self) -> tuple[list[str], tuple[int, ...]]:
        """Extra arguments of the world process and the fds it inherits (the plan itself
        is in the run's spec)."""
        self.read_fd, self.write_fd = os.pipe()
        return ["--control-fd", str(self.write_fd)], (self.write_fd,)

    def world_started(self) -> None:
        assert self.write_fd is not None
        os.close(self.write_fd)  # the world holds the only write end: EOF when it ends
        t = threading.Thread(target=self._read, daemon=True)
        t.start()
        self.threads.append(t)

    def start_badactor(self, argv: list[str], env: dict[str, str]) -> Any:
        if not self.plan.has("badactor"):
            return None
        from model.faultplan import BadActor

        watch = sorted({f.target for f in self.plan.faults
                        if isinstance(f, BadActor) and f.mode == "spoof"})
        argv = [*argv, *(a for t in watch for a in ("--watch", str(t)))]
        self.badactor = subprocess.Popen([sys.executable, "-m", "launcher.badactor", *argv],
                                         env=env, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True)
        t = threading.Thread(target=self._read_reports, daemon=True)
        t.start()
        self.threads.append(t)
        return self.badactor

    # -- actions ---------------------------------------------------------------------------
    def _read(self) -> None:
        assert self.read_fd is not None
        with open(self.read_fd) as f:
            for line in f:
                try:
                    ev = json.loads(line)
                except ValueError:
                    continue
                try:
                    self.handle(ev)
                except Exception as exc:  # noqa: BLE001 - a failed action must not stop the run
                    print(f"launcher: fault {ev.get('kind')} failed: {exc}", file=sys.stderr)

    def _robot(self, rid: int) -> Any:
        """The current (newest) process child of robot rid."""
        kids = [ch for ch in list(self.sup.children) if ch.role == "robot" and ch.rid == rid]
        return kids[-1] if kids else None

    def _log(self, ev: dict[str, Any], rid: int | None, **what: Any) -> None:
        with self.lock:
            self.actions.append({"step": ev["step"], "kind": ev["kind"], "id": rid,
                                 "wall_s": round(time.monotonic() - self.t0, 3), **what})

    def handle(self, ev: dict[str, Any]) -> None:
        kind = ev["kind"]
        if kind == "badactor":
            self._badactor(ev)
            return
        sig = {"crash": signal.SIGKILL, "pause": signal.SIGSTOP, "resume": signal.SIGCONT}
        for rid in ev["ids"]:
            ch = self._robot(rid)
            if ch is None:
                self._log(ev, rid, error="no such robot process")
            elif kind == "restart":
                self._restart(ev, rid)
            elif kind in sig:
                ch.on(FAULT_EVENTS[kind])  # before the signal: its exit is then expected
                ch.proc.send_signal(sig[kind])
                self._log(ev, rid, pid=ch.proc.pid, signal=sig[kind].name)

    def _restart(self, ev: dict[str, Any], rid: int) -> None:
        old = self._robot(rid)
        if old is not None and old.proc.poll() is None:
            try:
                old.proc.wait(timeout=5.0)  # the SIGKILL of the crash has to land first
            except subprocess.TimeoutExpired:
                self._log(ev, rid, error=f"old process {old.proc.pid} still running")
                return
        ch = self.sup.start_robot(rid, ["--restarted"])
        ch.restart = True
        self._log(ev, rid, pid=ch.proc.pid, started=True)

    def _badactor(self, ev: dict[str, Any]) -> None:
        if self.badactor is None or self.badactor.stdin is None:
            self._log(ev, None, error="no bad-actor process")
            return
        try:
            self.badactor.stdin.write(json.dumps(ev) + "\n")
            self.badactor.stdin.flush()
        except OSError as exc:
            self._log(ev, None, error=str(exc))
            return
        self._log(ev, ev["ids"][0], badactor=ev["detail"]["mode"])

    def _read_reports(self) -> None:
        assert self.badactor is not None and self.badactor.stdout is not None
        for line in self.badactor.stdout:
            try:
                rep = json.loads(line)
            except ValueError:
                continue
            with self.lock:
                self.reports.append(rep)

    # -- the end ---------------------------------------------------------------------------
    def before_stop(self) -> None:
        """Paused robots get SIGCONT first, so they can stop politely; the bad actor leaves
        when its stdin closes."""
        for ch in list(self.sup.children):
            if ch.paused and ch.proc.poll() is None:
                ch.proc.send_signal(signal.SIGCONT)
                ch.on(ChildEvent.RESUME)
        if self.badactor is not None and self.badactor.stdin is not None:
            try:
                self.badactor.stdin.close()
            except OSError:
                pass

    def summary(self) -> dict[str, Any]:
        for t in self.threads:
            t.join(timeout=2.0)
        with self.lock:
            out: dict[str, Any] = {"fault_actions": list(self.actions)}
            if self.badactor is not None:
                out["badactor"] = list(self.reports)
            return out
