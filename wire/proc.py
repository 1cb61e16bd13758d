"""Process plumbing shared by every bso-swarm process: parent-death signal, stop flag."""

from __future__ import annotations

import ctypes
import os
import signal
import threading

PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (even by SIGKILL); if the
    parent is already gone, exit now."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except OSError:  # not Linux: rely on the supervisor
        return
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)


def stop_event() -> threading.Event:
    """An Event set by SIGTERM or SIGINT, so loops end cleanly and close their session."""
    ev = threading.Event()

    def handler(signum: int, frame: object) -> None:
        ev.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return ev
