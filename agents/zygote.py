"""A fork server for robot processes: imports everything a robot needs except zenoh, then
forks one child per robot on request. Each child imports zenoh and opens its own session
only after the fork, so no process ever forks with zenoh loaded (REFERENCE.md section 4),
while the children share the parent's numpy and Python pages copy-on-write: start-up takes
milliseconds instead of ~0.35 s of imports per robot, and each robot's PSS drops (see
docs/performance.md).

Protocol on stdin/stdout, one JSON object per line:
    in:  {"argv": [...agents.node arguments...], "id": 3}
    out: {"started": 3, "pid": 12345}
    out: {"exited": 12345, "code": 0}          (code < 0: killed by signal -code)
stdin closed: no more robots; the zygote exits once every child has exited.
"""

from __future__ import annotations

import gc
import json
import os
import select
import signal
import sys
from typing import Any

import msgpack  # noqa: F401  (preloaded for the children)
import numpy  # noqa: F401

import agents.node
import agents.robot  # noqa: F401
from wire.proc import die_with_parent


def _child(argv: list[str], zygote_pid: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)
    os.dup2(devnull, 1)  # stdout is the zygote's report channel: not the robot's
    code = 1
    try:
        code = agents.node.main([*argv, "--parent-pid", str(zygote_pid)])
    except SystemExit as exc:
        if isinstance(exc.code, int) or exc.code is None:
            code = exc.code or 0
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:  # noqa: BLE001 - report, never fall back into the zygote loop
        import traceback

        traceback.print_exc()
    finally:
        sys.stderr.flush()
        os._exit(code)


WARMUP_TICKS = 30  # enough for the tuner's first rollouts (it updates every few steps)


def _warm_up() -> None:
    """Pay the first-call costs once, here, instead of in every child (~9 ms of lazy
    initialisation in the first Robot() alone, numpy's random and ufunc set-up, the
    codecs' first messages): two throwaway robots, a leader and a follower 1 m behind it,
    exchange WARMUP_TICKS inboxes and outboxes through the real codecs. Their garbage is
    collected before gc.freeze, so the children share only the warmed caches."""
    import math

    from agents.config import robot_config
    from agents.robot import Robot
    from model.spec import spec_for
    from wire.messages import decode_inbox, decode_outbox, encode, inbox_message, outbox_message

    cfg = robot_config(spec_for(2, WARMUP_TICKS, 0))
    robots = [Robot(0, cfg, 0, leader=True), Robot(1, cfg, 0, leader=False)]
    bcs: dict[int, dict] = {}  # type: ignore[type-arg]
    seen: dict[int, list[list[Any]]] = {0: [[1, 1.0, math.pi]], 1: [[0, 1.0, 0.0]]}
    for k in range(WARMUP_TICKS):
        out = {}
        for i, r in enumerate(robots):
            bc = [[j, bcs[j]] for j, _, _ in seen[i] if j in bcs]
            data = encode(inbox_message(i, k, k, 0.1 * k, math.pi / 2, seen[i], bc))
            out[i] = decode_outbox(encode(outbox_message(r.step(decode_inbox(data, i)))), i)
        bcs = {i: o["bc"] for i, o in out.items()}


def _report(obj: dict[str, int]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _reap(children: set[int]) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        children.discard(pid)
        code = os.waitstatus_to_exitcode(status)
        _report({"exited": pid, "code": code})


def main() -> int:
    die_with_parent(int(sys.argv[1]) if len(sys.argv) > 1 else None)
    # SIGINT/SIGTERM: pass on to the children, keep reaping until they are gone
    children: set[int] = set()

    def forward(signum: int, frame: object) -> None:
        for pid in list(children):
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass

    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    _warm_up()
    gc.collect()
    gc.freeze()  # keep the preloaded objects' pages shared with the children
    me = os.getpid()
    open_in = True
    buf = b""
    while open_in or children:
        r, _, _ = select.select([0] if open_in else [], [], [], 0.05)
        if r:
            chunk = os.read(0, 65536)
            if not chunk:
                open_in = False
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                req = json.loads(line)
                pid = os.fork()
                if pid == 0:
                    _child(req["argv"], me)
                children.add(pid)
                _report({"started": req["id"], "pid": pid})
        _reap(children)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
