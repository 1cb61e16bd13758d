"""`launcher spawn`: a whole run as real processes, supervised.

The world process is the run's Zenoh router (tcp/127.0.0.1, a free port, scouting off, the
run's logins and ACL: launcher/busauth.py) and tells the launcher its endpoint over a pipe;
the launcher then starts one process per robot (subprocess: fork+exec, never a bare fork after
importing zenoh), shows the world's progress, and ends every child it started: at the end,
on Ctrl-C, or when a process dies unexpectedly. Children also die with it on SIGKILL (Linux
parent-death signal). The supervisor is a small state machine (`Phase`). With
`router="launcher"` (`--bus-router launcher`) the launcher opens the router itself and the
world is one more client: one more hop per message (docs/performance.md).
"""

from __future__ import annotations

import json
import os
import queue
import secrets
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from launcher.busauth import RunCredentials
from launcher.progress import Progress
from launcher.supervision import ChildEvent, ChildMachine, ChildState, Phase, next_phase
from model.spec import RunSpec
from wire import access
from wire.status import EXIT_NAMES

ACL_ENV = "BSO_BUS_ACL"  # "off": no access control (benchmarks only: docs/security.md)
STOP_GRACE_S = 5.0
READY_BASE_S, READY_PER_ROBOT_S = 30.0, 0.3  # the world waits this long for every process:
# on a loaded 2-core machine 500 robots took over 30 s to come up, 1000 over 130 s
RECORDER_END_S = 30.0  # the recorder's last flush and footer after the run (it drains first)
ENDPOINT_WAIT_S = 60.0  # the world as router: its endpoint within this (imports, a loaded box)
ROUTERS = ("world", "launcher")  # which process is the run's Zenoh router


class ForkedProc:
    """A robot process forked by the zygote (agents.zygote): the Popen calls the
    supervisor uses, fed by the zygote's exit reports; signals go by PID."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self._done = threading.Event()

    def exited(self, code: int) -> None:
        self.returncode = code
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(f"robot pid {self.pid}", timeout or 0.0)
        return self.returncode  # type: ignore[return-value]

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Zygote:
    """Client of the robot fork server: start robots, learn their PIDs and exit codes."""

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "agents.zygote", str(os.getpid())], env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.started: queue.SimpleQueue[tuple[int, int]] = queue.SimpleQueue()
        self.procs: dict[int, ForkedProc] = {}
        self.early: dict[int, int] = {}
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if "started" in msg:
                self.started.put((msg["started"], msg["pid"]))
            elif "exited" in msg:
                with self.lock:
                    fp = self.procs.get(msg["exited"])
                    if fp is None:
                        self.early[msg["exited"]] = msg["code"]
                    else:
                        fp.exited(msg["code"])
        with self.lock:  # the zygote is gone: so are its children (parent-death signal)
            for fp in self.procs.values():
                if fp.returncode is None:
                    fp.exited(-signal.SIGKILL)

    def spawn(self, rid: int, argv: list[str]) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((json.dumps({"id": rid, "argv": argv}) + "\n").encode())
        self.proc.stdin.flush()

    def collect(self, count: int, timeout: float = 30.0,
                keep_open: bool = False) -> dict[int, ForkedProc]:
        """The next `count` robots started; then, unless keep_open (robots may be started
        again: fault restarts), stdin closes and the zygote leaves once its robots have."""
        out = {}
        for _ in range(count):
            rid, pid = self.started.get(timeout=timeout)
            fp = ForkedProc(pid)
            with self.lock:
                self.procs[pid] = fp
                if pid in self.early:
                    fp.exited(self.early.pop(pid))
            out[rid] = fp
        assert self.proc.stdin is not None
        if not keep_open:
            self.proc.stdin.close()  # no more robots: the zygote leaves when they have
        return out

    def close(self) -> None:
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except OSError:
                pass


@dataclass
class Child:
    role: str  # "world", "robot", "recorder" or "badactor" (faults)
    rid: int | None
    proc: Any  # subprocess.Popen, or ForkedProc for robots forked by the zygote
    machine: ChildMachine = field(default_factory=ChildMachine)
    restart: bool = False  # faults: started again by a planned restart

    def __post_init__(self) -> None:
        self.machine.step(ChildEvent.STARTED)

    def on(self, event: ChildEvent) -> None:
        """Feed the child's state machine; an event after its exit changes nothing."""
        if self.machine.state is not ChildState.EXITED:
            self.machine.step(event)

    @property
    def paused(self) -> bool:
        return self.machine.state is ChildState.PAUSED

    def describe(self) -> dict[str, Any]:
        rc = self.proc.returncode
        d: dict[str, Any] = {"role": self.role, "pid": self.proc.pid}
        if self.rid is not None:
            d["id"] = self.rid
        if rc is None:
            d["exit"] = None
        elif rc < 0:
            try:
                d["signal"] = signal.Signals(-rc).name
            except ValueError:
                d["signal"] = f"SIG{-rc}"
        else:
            d["exit_code"] = rc
        if self.machine.crashed_by_plan:
            d["fault"] = "crash"
        if self.restart:
            d["restart"] = True
        return d


@dataclass
class SpawnConfig:
    spec: RunSpec
    out: Path
    quiet: bool = False
    extra_env: dict[str, str] = field(default_factory=dict)
    command_line: str = ""
    router: str = "world"  # ROUTERS: the world process is the router, or the launcher


class Supervisor:
    def __init__(self, cfg: SpawnConfig) -> None:
        self.cfg = cfg
        self.phase = Phase.STARTING
        self.children: list[Child] = []
        self.run_id = f"r{os.getpid()}{secrets.token_hex(3)}"
        self.status: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self.unexpected: list[str] = []
        self.startup_s: float | None = None  # launch -> every robot process up
        self.recorder: Child | None = None
        self.faultctl: Any = None  # faults: launcher.faultctl.FaultControl for a fault plan
        self.robot_args: dict[int, list[str]] = {}
        self.spec_path = cfg.out / "spec.json"
        self.progress: dict[str, Any] | None = None  # the world's last progress status
        self.failed: str | None = None  # the world's "failed" reason
        self.creds = RunCredentials(self.run_id, cfg.spec.n, cfg.spec.processes.shards)
        self.router_file: Path | None = None  # set: the world opens the router (spawn)
        self.on_bus: Callable[[str], None] | None = None  # the world's endpoint, once up

    def to(self, phase: Phase) -> None:
        self.phase = next_phase(self.phase, phase)

    def _bus(self, who: str) -> list[str]:
        """How a child finds the bus: the path of its private client config (endpoint and
        credentials, launcher/busauth.py), never the credentials themselves."""
        return ["--zenoh-config", str(self.creds.client_file(who))]

    def _common_args(self, who: str) -> list[str]:
        """A child's identity on the bus and the run's spec: never a re-spelled option."""
        return ["--spec", str(self.spec_path), "--run", self.run_id, *self._bus(who)]

    def _start(self, role: str, rid: int | None, argv: list[str], stdin: int | None = None,
               pass_fds: tuple[int, ...] = ()) -> Child:
        env = {**os.environ, **self.cfg.extra_env, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen([sys.executable, "-m", *argv], env=env,
                                stdin=subprocess.DEVNULL if stdin is None else stdin,
                                pass_fds=pass_fds)
        ch = Child(role, rid, proc)
        self.children.append(ch)
        return ch

    def start_all(self) -> None:
        c, spec = self.cfg, self.cfg.spec
        if spec.processes.zygote:  # its imports and warm-up meanwhile
            self.zygote = Zygote({**os.environ, **c.extra_env, "PYTHONUNBUFFERED": "1"})
        serve = self.router_file is not None
        bus = ["--spec", str(self.spec_path), "--run", self.run_id, "--zenoh-config",
               str(self.router_file)] if serve else self._common_args(access.WORLD)
        world = ["world.node", *bus, "--out", str(c.out),
                 "--parent-pid", str(os.getpid()), "--ready-timeout",
                 str(READY_BASE_S + READY_PER_ROBOT_S * spec.n)]
        if spec.record.enabled:
            world += ["--wait-recorder"]
        # faults: the plan is in the spec; its process actions come back over a private pipe
        fds: tuple[int, ...] = ()
        if spec.faults:
            from launcher.faultctl import FaultControl

            self.faultctl = FaultControl(self, spec.faults, c.out)
            extra, fds = self.faultctl.world_args()
            world += extra
        ep_r = -1
        if serve:
            ep_r, ep_w = os.pipe()
            world += ["--endpoint-fd", str(ep_w)]
            fds = (*fds, ep_w)
        try:
            self._start("world", None, world, pass_fds=fds)
        finally:
            if serve:
                os.close(ep_w)
        if serve:
            endpoint = _read_endpoint(ep_r, self.world().proc)
            if endpoint is None:
                self.failed = "the world process did not open the run's router"
                if self.world().proc.poll() is None:
                    self.world().proc.kill()
                return
            self.creds.write_clients(endpoint)
            if self.on_bus is not None:
                self.on_bus(endpoint)
        if self.faultctl is not None:
            self.faultctl.world_started()
            env = {**os.environ, **c.extra_env, "PYTHONUNBUFFERED": "1"}
            bad = self.faultctl.start_badactor(
                ["--run", self.run_id, *self._bus(access.BADACTOR), "--parent-pid",
                 str(os.getpid())],
                env)
            if bad is not None:
                self.children.append(Child("badactor", None, bad))
        # end faults
        if spec.record.enabled:
            self._start_recorder()
        for s in range(spec.processes.shards if spec.processes.shards > 1 else 0):
            self._start("shard", s, ["world.shard", *self._common_args(access.shard_user(s)),
                                     "--shard", str(s), "--parent-pid", str(os.getpid()),
                                     "--start-timeout", str(60.0 + READY_BASE_S
                                                            + READY_PER_ROBOT_S * spec.n)])
        # a robot up early must not give up while the world waits for the last one
        idle = str(60.0 + READY_BASE_S + READY_PER_ROBOT_S * spec.n)
        robot_args = {i: ["--id", str(i), *self._common_args(access.robot_user(i)),
                          "--idle-timeout", idle] for i in range(spec.n)}
        self.robot_args = robot_args
        if not spec.processes.zygote:
            for i, argv in robot_args.items():
                self._start("robot", i, ["agents.node", *argv, "--parent-pid", str(os.getpid())])
        else:
            for i, argv in robot_args.items():
                self.zygote.spawn(i, argv)
            keep = spec.faults.has("restart")  # faults: restarted robots fork from it mid-run
            for i, fp in sorted(self.zygote.collect(spec.n, keep_open=keep).items()):
                self.children.append(Child("robot", i, fp))
        self.record_event(self._started_line())

    def start_robot(self, rid: int, extra: list[str]) -> Child:
        """One more robot process mid-run (faults: a restart), like the first ones."""
        argv = [*self.robot_args[rid], *extra]
        zyg = getattr(self, "zygote", None)
        if zyg is None:
            return self._start("robot", rid, ["agents.node", *argv, "--parent-pid",
                                              str(os.getpid())])
        zyg.spawn(rid, argv)
        ch = Child("robot", rid, zyg.collect(1, keep_open=True)[rid])
        self.children.append(ch)
        return ch

    def world(self) -> Child:
        return self.children[0]

    def check_children(self) -> None:
        """Feed each child's exit to its state machine; a robot or the recorder that fails
        without being asked to end is unexpected. (One that exits 0 left on a "done": the
        world's liveliness log tells whether that was before the run's end, `_left_early`.)
        The world's end is judged by its exit and its summary; the bad actor is no one's
        concern."""
        for ch in list(self.children):
            rc = ch.proc.poll()
            if rc is None or ch.machine.state is ChildState.EXITED:
                continue
            ch.on(ChildEvent.EXIT)
            if ch.machine.exit_expected or rc == 0 or ch.role not in ("robot", "recorder",
                                                                      "shard"):
                continue
            who = f"{ch.role} {ch.rid}" if ch.role in ("robot", "shard") else ch.role
            how = f"signal {-rc}" if rc < 0 else f"exit code {rc}" + (
                f" ({EXIT_NAMES[rc]})" if rc in EXIT_NAMES else "")
            msg = f"{who} (pid {ch.proc.pid}) ended during the run with {how}"
            if msg not in self.unexpected:
                self.unexpected.append(msg)
                print(f"launcher: {msg}", file=sys.stderr)
                self.record_event(f"launcher: {msg}", "WARN")

    # --- recording (docs/recording.md): the recorder process and its event channel ---

    def _start_recorder(self) -> None:
        c = self.cfg
        self.recorder = self._start("recorder", None, [
            "world.recorder", *self._common_args(access.RECORDER), "--out", str(c.out / "run.rrd"),
            "--command-line", c.command_line or "(library)", "--control-stdin",
            "--parent-pid", str(os.getpid())], stdin=subprocess.PIPE)

    def record_event(self, text: str, level: str = "INFO") -> None:
        """One line in the recording's event log (faults and elections can use it too)."""
        self._to_recorder({"event": text, "level": level})

    def _to_recorder(self, msg: dict[str, Any]) -> None:
        rec = self.recorder
        if rec is None or rec.proc.poll() is not None or rec.proc.stdin.closed:
            return
        try:
            rec.proc.stdin.write((json.dumps(msg, default=str) + "\n").encode())
            rec.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass

    def _started_line(self) -> str:
        parts = [f"{ch.role}{'' if ch.rid is None else ' ' + str(ch.rid)} pid {ch.proc.pid}"
                 for ch in self.children if ch.role != "robot"]
        pids = [ch.proc.pid for ch in self.children if ch.role == "robot"]
        zyg = getattr(self, "zygote", None)
        if zyg is not None:
            parts.append(f"zygote pid {zyg.proc.pid}")
        return (f"launcher: started {', '.join(parts)}, {len(pids)} robot processes (pids "
                f"{min(pids, default=0)}-{max(pids, default=0)})")

    def end_recording(self, summary: dict[str, Any]) -> None:
        """Hand the recorder the summary, let it write its last frames and footer."""
        rec = self.recorder
        if rec is None:
            return
        exits = [ch.describe() for ch in self.children if ch.role != "recorder"]
        odd = [d for d in exits if d.get("exit_code") != 0]
        self.record_event(f"launcher: {len(exits) - len(odd)} of {len(exits)} processes "
                          "exited 0" + "".join(f"; {d['role']} {d.get('id', '')} pid "
                                               f"{d['pid']}: {d.get('signal', d.get('exit_code'))}"
                                               + (f" (planned {d['fault']})" if "fault" in d
                                                  else "")
                                               for d in odd),
                          "INFO" if all("fault" in d for d in odd) else "WARN")
        self._to_recorder({"end": summary})
        try:
            rec.proc.stdin.close()
        except OSError:
            pass
        rec.on(ChildEvent.STOP)
        try:
            rec.proc.wait(timeout=RECORDER_END_S)
        except subprocess.TimeoutExpired:
            rec.proc.send_signal(signal.SIGTERM)
            try:
                rec.proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                rec.proc.kill()
                rec.proc.wait()

    # --- end of recording ---

    def stop_all(self) -> None:
        """Polite first (SIGTERM), then SIGKILL after the grace period: only our children.
        The recorder is not stopped here: it ends with `end_recording`, after the others."""
        if self.faultctl is not None:
            self.faultctl.before_stop()
        zyg = getattr(self, "zygote", None)
        if zyg is not None:
            zyg.close()
        for ch in self.children:
            if ch.role == "recorder":
                continue
            if ch.proc.poll() is None:
                ch.on(ChildEvent.STOP)
                ch.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for ch in self.children:
            if ch.role == "recorder":
                continue
            try:
                ch.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                ch.proc.kill()
                try:
                    ch.proc.wait(timeout=STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    print(f"launcher: pid {ch.proc.pid} did not end", file=sys.stderr)
        zyg = getattr(self, "zygote", None)
        if zyg is not None:
            try:
                zyg.proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                zyg.proc.kill()
                zyg.proc.wait()


def _put_status(sup: Supervisor, data: bytes) -> None:
    from wire.messages import WireError
    from wire.status import decode_status

    try:
        sup.status.put(dict(decode_status(data)))
    except WireError:  # malformed: not from the world (counted nowhere: anyone can put)
        pass


def spawn(cfg: SpawnConfig) -> int:
    """Run it all; returns the exit code of `launcher spawn` (0 only for a whole run)."""
    from wire import keys
    from wire.zsession import (
        RouterSecurity,
        bound_endpoint,
        client_config,
        open_session,
        router_config,
    )

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    # explicit, so a launcher started with SIGINT ignored (a background job) still stops
    # politely, and SIGTERM is a polite stop too
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    from agents.config import resolve_controller

    spec = resolve_controller(cfg.spec.check())  # it loads here before any process starts
    if spec != cfg.spec:
        cfg = replace(cfg, spec=spec)
    sup = Supervisor(cfg)
    cfg.out.mkdir(parents=True, exist_ok=True)
    spec.save(sup.spec_path)
    acl = None if os.environ.get(ACL_ENV) == "off" else \
        access.acl_config(sup.run_id, access.roster(spec.n, spec.processes.shards),
                          shards=spec.processes.shards)
    bus: dict[str, Any] = {}  # the launcher's session and its subscriber to the world status

    def follow(session: Any) -> None:
        bus["session"] = session
        bus["sub"] = session.declare_subscriber(
            keys.world_status(sup.run_id), lambda s: _put_status(sup, s.payload.to_bytes()))

    try:
        if cfg.router == "launcher":  # the launcher's own session is the router
            follow(open_session(router_config(
                security=RouterSecurity(users_file=sup.creds.users_file, acl=acl))))
            sup.creds.write_clients(bound_endpoint(bus["session"]))
        else:  # the world's: the launcher is a client of it, once it listens
            sup.router_file = sup.creds.router_file(acl)
            sup.on_bus = lambda ep: follow(open_session(client_config(
                config_file=sup.creds.client_file(access.LAUNCHER))))
    except BaseException:
        sup.creds.close()
        raise
    bar = Progress(spec.steps, "spawn", enabled=False if cfg.quiet else None)
    interrupted = False
    t0 = time.monotonic()
    if cfg.router not in ROUTERS:
        raise ValueError(f"router must be one of {ROUTERS}, not {cfg.router!r}")
    try:
        sup.start_all()
        sup.to(Phase.RUNNING)
        _watch(sup, cfg, bar, t0)
    except KeyboardInterrupt:
        interrupted = True
        print("\nlauncher: interrupted, stopping every process", file=sys.stderr)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut cleanup
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        bar.close()
        sup.to(Phase.STOPPING)
        world_rc = None
        if sup.children and not interrupted:
            try:
                world_rc = sup.world().proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                world_rc = None
        sup.check_children()
        time.sleep(0.3)  # robots leave on the world's "done"
        sup.stop_all()
        sup.to(Phase.DONE)
        if "session" in bus:
            bus["sub"].undeclare()
            bus["session"].close()
        sup.creds.close()
    return _finish(sup, cfg, world_rc, interrupted, time.monotonic() - t0)


def _read_endpoint(fd: int, world: Any) -> str | None:
    """The endpoint line the world (the run's router) writes to its pipe; None if it ends
    or says nothing within ENDPOINT_WAIT_S."""
    buf = b""
    deadline = time.monotonic() + ENDPOINT_WAIT_S
    try:
        while b"\n" not in buf and time.monotonic() < deadline:
            r, _, _ = select.select([fd], [], [], 0.2)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    break
                buf += chunk
            elif world.poll() is not None:
                break
    finally:
        os.close(fd)
    line = buf.split(b"\n", 1)[0].decode(errors="replace").strip()
    return line if b"\n" in buf and line.startswith("tcp/") else None


CHECK_EVERY_S = 0.2


def _watch(sup: Supervisor, cfg: SpawnConfig, bar: Progress, t0: float) -> None:
    """Until the world process ends: show its progress, check every child."""
    last_check = time.monotonic()
    warned_late = 0
    while sup.world().proc.poll() is None:
        if time.monotonic() - last_check >= CHECK_EVERY_S:
            sup.check_children()
            last_check = time.monotonic()
        try:
            st = sup.status.get(timeout=CHECK_EVERY_S)
        except queue.Empty:
            continue
        if not _status_ok(st):  # anyone on the bus can publish there: docs/faults.md
            continue
        if st["event"] == "progress":
            sup.progress = st
            err = st["mean_error_m"]
            bar.update(st["step"], f"t {st['sim_time_s']:.1f} s, err "
                       f"{'n/a' if err is None else f'{err:.3f}'} m, "
                       f"{st['ticks_per_s']:.0f} ticks/s")
            if not cfg.quiet:
                warned_late = _warn_late(st, warned_late)
        elif st["event"] == "ready":
            sup.startup_s = time.monotonic() - t0
            if not cfg.quiet:
                print(f"launcher: {cfg.spec.n} robots ready {sup.startup_s:.2f} s after "
                      "launch", file=sys.stderr)
        elif st["event"] == "failed":
            sup.failed = str(st.get("reason", "unknown"))


def _warn_late(st: dict[str, Any], warned: int) -> int:
    """A console line when late ticks first appear, and each time they double."""
    late = st.get("late_ticks")
    if not isinstance(late, int) or late <= warned or (warned and late < 2 * warned):
        return warned
    print(f"launcher: {late} late ticks so far (a robot's outbox missed its tick) at step "
          f"{st['step']}", file=sys.stderr)
    return late


def _status_ok(st: Any) -> bool:
    """A world status the loop can read: progress needs its fields with the right types."""
    if not isinstance(st, dict) or not isinstance(st.get("event"), str):
        return False
    if st["event"] != "progress":
        return True
    num = (int, float)
    return (isinstance(st.get("step"), int) and isinstance(st.get("sim_time_s"), num)
            and isinstance(st.get("ticks_per_s"), num)
            and (st.get("mean_error_m") is None or isinstance(st.get("mean_error_m"), num)))


def _read_summary(path: Path) -> dict[str, Any] | None:
    try:
        got = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return got if isinstance(got, dict) else None


def _salvaged(sup: Supervisor, cfg: SpawnConfig) -> dict[str, Any]:
    """A summary for a run whose world wrote none (it was killed, or never started): what
    the CSVs it left hold (whole rows) and the last progress it reported."""
    from world import runlog

    spec = cfg.spec
    got: dict[str, Any] = {}
    try:
        got = runlog.salvage(cfg.out)
    except (OSError, ValueError) as exc:
        got = {"salvaged": False, "salvage_error": str(exc)}
    reported = sup.progress["step"] if sup.progress else 0
    return {"mode": "distributed", **spec.describe(), "clock": spec.clock.name,
            "interrupted": True, **got, "steps": int(got.get("steps", 0) or 0),
            "last_progress_step": reported}


def _left_early(sup: Supervisor, summary: dict[str, Any]) -> list[int]:
    """Robots that left the bus while the run went on without a planned fault (a robot
    ended by a forged "done" exits 0, so only the world's liveliness log shows it)."""
    planned = {ch.rid for ch in sup.children if ch.role == "robot" and (
        ch.machine.crashed_by_plan or ChildState.PAUSED in ch.machine.history or ch.paused)}
    last = int(summary.get("steps", 0)) - 1
    out = set()
    for ev in summary.get("liveliness_events", []):
        if ev.get("event") == "down" and ev.get("tick", last) < last \
                and ev.get("robot") not in planned:
            out.add(int(ev["robot"]))
    return sorted(out)


def _verdict(sup: Supervisor, cfg: SpawnConfig, summary: dict[str, Any],
             world_rc: int | None, interrupted: bool) -> tuple[int, str]:
    """(exit code, one line) for how the run ended."""
    steps, want = summary.get("steps", 0), cfg.spec.steps
    if interrupted:
        return 130, f"interrupted (Ctrl-C) at step {steps} of {want}"
    if sup.failed is not None:
        return 1, f"the run did not start: {sup.failed}"
    failure = summary.get("shard_failure")
    if isinstance(failure, dict):  # world shards: one died or went silent (docs/scaling.md)
        return 1, (f"shard {failure.get('shards')} failed at step {failure.get('tick')} of "
                   f"{want} ({failure.get('reason')}); the run ended there")
    if world_rc != 0:
        how = "did not end" if world_rc is None else (
            f"was killed by signal {-world_rc}" if world_rc < 0 else f"exited with {world_rc}")
        return 1, f"the world process {how} at step {steps} of {want}"
    if steps < want:
        return 1, f"the run stopped at step {steps} of {want}"
    if sup.unexpected:
        return 1, f"{len(sup.unexpected)} process(es) ended during the run: " + \
            "; ".join(sup.unexpected)
    return 0, f"completed {steps} of {want} steps"


def _finish(sup: Supervisor, cfg: SpawnConfig, world_rc: int | None, interrupted: bool,
            wall_s: float) -> int:
    path = cfg.out / "summary.json"
    summary = _read_summary(path) or _salvaged(sup, cfg)
    for rid in _left_early(sup, summary):
        msg = f"robot {rid} left the bus during the run (no planned fault)"
        if not any(m.startswith(f"robot {rid} ") for m in sup.unexpected):
            sup.unexpected.append(msg)
            print(f"launcher: {msg}", file=sys.stderr)
    summary["processes"] = [ch.describe() for ch in sup.children]
    summary["unexpected_exits"] = sup.unexpected
    summary["launcher_wall_s"] = wall_s
    summary["startup_s"] = sup.startup_s
    code, line = _verdict(sup, cfg, summary, world_rc, interrupted)
    summary["end"] = {"ok": code == 0, "exit_code": code, "reason": line,
                      "steps": summary.get("steps", 0), "of": cfg.spec.steps}
    if sup.faultctl is not None:
        summary.update(sup.faultctl.summary())
    if sup.recorder is not None:  # after the fault actions: the recorder gets it all
        sup.end_recording(summary)
        summary["processes"] = [ch.describe() for ch in sup.children]
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    for text in _console_lines(summary):
        print(text)
    for e in summary.get("controller_errors") or []:
        print(f"launcher: robot {e['id']} failed at tick {e['tick']}: {e['reason']}",
              file=sys.stderr)
    if code != 0:
        print(f"launcher: {line}; outputs in {cfg.out}/", file=sys.stderr)
        return code
    print(f"outputs in {cfg.out}/ (spec.json, summary.json, swarm.csv, robots.csv, poses.csv"
          f"{', run.rrd' if cfg.spec.record.enabled else ''})")
    return 0


def _console_lines(summary: dict[str, Any]) -> list[str]:
    from launcher.report import summary_lines

    return summary_lines(summary)
