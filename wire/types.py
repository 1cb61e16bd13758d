"""The messages as TypedDicts: plain dicts at run time (no cost on the hot path), their
fields visible to mypy. Each mirrors a field table of wire/schema.py (tests/test_schema.py
checks names and types agree)."""

from __future__ import annotations

from typing import Any, Literal, TypedDict

import numpy as np


class Broadcast(TypedDict):
    """What a robot tells its neighbours each tick (schema.BROADCAST)."""

    role: str
    heading: float
    side: int
    lh: float | None
    lseq: int
    hops: int
    target: int
    tdist: float
    prog: float
    formed: bool
    lx: float | None
    ly: float | None
    epoch: int
    lid: int
    cand: int
    crank: int
    chain: int
    wll: int
    wlr: int


class Telemetry(TypedDict):
    """What a robot tells the world only (schema.TELEMETRY)."""

    e: list[float] | None
    gains: list[float] | None
    fbest: float | None
    fmean: float | None


class Outbox(TypedDict):
    """A robot's answer to a tick, as decoded (schema.OUTBOX; no schema and kind)."""

    id: int
    seq: int
    tick: int
    cmd: list[float]
    bc: Broadcast
    tel: Telemetry


class Inbox(TypedDict):
    """What robot `to` may know at a tick, as decoded (schema.INBOX). `det` entries are
    [j, range m, bearing rad] lists, `bc` entries [j, Broadcast] lists."""

    to: int
    seq: int
    tick: int
    t: float
    heading: float
    det: list[list[Any]]
    bc: list[list[Any]]


class Truth(TypedDict):
    """A world/tick message as decoded (schema.TRUTH): arrays and per-robot id lists."""

    tick: int
    t: float
    poses: np.ndarray
    alive: list[int]
    present: np.ndarray
    rows: np.ndarray
    det: list[list[int]]
    msgs: list[int]
    wall_s: float
    user: dict[int, dict[str, float]]


class ReadyStatus(TypedDict):
    """schema.STATUS["ready"]."""

    event: Literal["ready"]
    ready_s: float


class ProgressStatus(TypedDict):
    """schema.STATUS["progress"]."""

    event: Literal["progress"]
    step: int
    steps: int
    sim_time_s: float
    mean_error_m: float | None
    ticks_per_s: float
    late_ticks: int


class FaultStatus(TypedDict):
    """schema.STATUS["fault"]: a world.faults event as it happens."""

    event: Literal["fault"]
    step: int
    t_s: float
    kind: str
    ids: list[int]
    detail: dict[str, Any]
    fault: int


class DoneStatus(TypedDict):
    """schema.STATUS["done"]."""

    event: Literal["done"]
    steps: int
    interrupted: bool


class FailedStatus(TypedDict):
    """schema.STATUS["failed"]."""

    event: Literal["failed"]
    reason: str
    missing: list[int]


class ControllerErrorStatus(TypedDict):
    """schema.STATUS["controller_error"]: a robot's controller failed (robot/i/status)."""

    event: Literal["controller_error"]
    id: int
    tick: int
    reason: str


Status = (ReadyStatus | ProgressStatus | FaultStatus | DoneStatus | FailedStatus
          | ControllerErrorStatus)
STATUS_TYPES: dict[str, type] = {"ready": ReadyStatus, "progress": ProgressStatus,
                                 "fault": FaultStatus, "done": DoneStatus,
                                 "failed": FailedStatus,
                                 "controller_error": ControllerErrorStatus}
