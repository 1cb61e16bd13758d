"""The two messages of a tick, as msgpack maps, and their checked decoders.

inbox  (world -> robot i, one per tick): what robot i may know this tick.
    {"schema": 1, "kind": "in", "to": i, "seq": n, "tick": k, "t": sim time s,
     "heading": own compass heading rad,
     "det": [[j, range m, bearing rad], ...],      # robots within sensor range
     "bc":  [[j, broadcast], ...]}                 # broadcasts of exactly those robots
outbox (robot i -> world, one per tick): the robot's command, broadcast and telemetry.
    {"schema": 1, "kind": "out", "id": i, "seq": n, "tick": k, "cmd": [v, w],
     "bc": broadcast, "tel": telemetry}
broadcast: {"role": "leader"|"follower", "heading", "side": -1|0|1, "lh": float|None,
            "lseq": leader stamp relayed (-1 none), "hops", "target": id|-1, "tdist", "prog",
            "lx", "ly": relayed offset to the leader, compass frame, or None,
            "formed": bool, tracking its slot closely (the leader: always)} (docs/protocol.md has every field).

Decoding checks size, types, ranges and finite values and raises WireError; callers count
and drop. Encoding is deterministic (same dict, same bytes).
"""

from __future__ import annotations

import math
from typing import Any

import msgpack

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 256 * 1024  # ~40x the largest honest inbox at N = 101 all in range
MAX_ROBOTS = 4096
MAX_ID = 65535
ROLES = ("leader", "follower")
BC_FIELDS = {"role", "heading", "side", "lh", "lseq", "hops", "target", "tdist", "prog", "lx", "ly", "formed"}
TEL_FIELDS = {"e", "gains", "fbest", "fmean"}
LIMIT_ABS = 1e9  # any float beyond this is nonsense for this world


class WireError(ValueError):
    """A message that is malformed, of another schema, out of range or not finite."""


def encode(msg: dict[str, Any]) -> bytes:
    return msgpack.packb(msg, use_bin_type=True)


def _unpack(data: bytes) -> dict[str, Any]:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError("payload is not bytes")
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=0,
                              max_ext_len=0)
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as exc:
        raise WireError(f"not msgpack: {exc.__class__.__name__}") from None
    if not isinstance(msg, dict):
        raise WireError("message is not a map")
    if msg.get("schema") != SCHEMA_VERSION:
        raise WireError(f"schema {msg.get('schema')!r} is not {SCHEMA_VERSION}")
    return msg


def _int(v: Any, name: str, lo: int, hi: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise WireError(f"{name} must be an int in [{lo}, {hi}]")
    return v


def _float(v: Any, name: str, lo: float = -LIMIT_ABS, hi: float = LIMIT_ABS) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise WireError(f"{name} must be a number")
    f = float(v)
    if not math.isfinite(f) or not lo <= f <= hi:
        raise WireError(f"{name} must be finite and in [{lo}, {hi}]")
    return f


def _bool(v: Any, name: str) -> bool:
    if not isinstance(v, bool):
        raise WireError(f"{name} must be a bool")
    return v


def _opt_float(v: Any, name: str) -> float | None:
    return None if v is None else _float(v, name)


def _floats(v: Any, name: str, n: int) -> list[float]:
    if not isinstance(v, list) or len(v) != n:
        raise WireError(f"{name} must be a list of {n} numbers")
    return [_float(x, name) for x in v]


def check_broadcast(bc: Any) -> dict[str, Any]:
    """Validate a broadcast map; returns a clean copy."""
    if not isinstance(bc, dict) or set(bc) != BC_FIELDS:
        raise WireError("broadcast has the wrong fields")
    if bc["role"] not in ROLES:
        raise WireError("broadcast role unknown")
    return {
        "role": bc["role"],
        "heading": _float(bc["heading"], "heading", -4.0, 4.0),
        "side": _int(bc["side"], "side", -1, 1),
        "lh": None if bc["lh"] is None else _float(bc["lh"], "lh", -4.0, 4.0),
        "lseq": _int(bc["lseq"], "lseq", -1, 2**62),
        "hops": _int(bc["hops"], "hops", -1, MAX_ROBOTS),
        "target": _int(bc["target"], "target", -1, MAX_ID),
        "tdist": _float(bc["tdist"], "tdist", -1.0, LIMIT_ABS),
        "prog": _float(bc["prog"], "prog", 0.0, LIMIT_ABS),
        "formed": _bool(bc["formed"], "formed"),
        "lx": _opt_float(bc["lx"], "lx"),
        "ly": _opt_float(bc["ly"], "ly"),
    }


def _check_tel(tel: Any) -> dict[str, Any]:
    if not isinstance(tel, dict) or set(tel) != TEL_FIELDS:
        raise WireError("telemetry has the wrong fields")
    return {
        "e": None if tel["e"] is None else _floats(tel["e"], "e", 3),
        "gains": None if tel["gains"] is None else _floats(tel["gains"], "gains", 9),
        "fbest": _opt_float(tel["fbest"], "fbest"),
        "fmean": _opt_float(tel["fmean"], "fmean"),
    }


def outbox_message(out: dict[str, Any]) -> dict[str, Any]:
    """The wire form of a robot's outbox dict (adds schema and kind)."""
    return {"schema": SCHEMA_VERSION, "kind": "out", **out}


def decode_outbox(data: bytes, expect_id: int | None = None) -> dict[str, Any]:
    """Decode and check a robot's outbox; `expect_id` rejects a message claiming another id."""
    msg = _unpack(data)
    if msg.get("kind") != "out" or set(msg) != {"schema", "kind", "id", "seq", "tick", "cmd",
                                                  "bc", "tel"}:
        raise WireError("not an outbox")
    rid = _int(msg["id"], "id", 0, MAX_ID)
    if expect_id is not None and rid != expect_id:
        raise WireError(f"outbox for id {rid} on the key of robot {expect_id}")
    return {
        "id": rid,
        "seq": _int(msg["seq"], "seq", 0, 2**62),
        "tick": _int(msg["tick"], "tick", 0, 2**62),
        "cmd": _floats(msg["cmd"], "cmd", 2),
        "bc": check_broadcast(msg["bc"]),
        "tel": _check_tel(msg["tel"]),
    }


def inbox_message(to: int, seq: int, tick: int, t: float, heading: float,
                  det: list[list[Any]], bc: list[list[Any]]) -> dict[str, Any]:
    return {"schema": SCHEMA_VERSION, "kind": "in", "to": to, "seq": seq, "tick": tick,
            "t": t, "heading": heading, "det": det, "bc": bc}


def decode_inbox(data: bytes, expect_to: int | None = None) -> dict[str, Any]:
    """Decode and check an inbox."""
    msg = _unpack(data)
    if msg.get("kind") != "in" or set(msg) != {"schema", "kind", "to", "seq", "tick", "t",
                                                 "heading", "det", "bc"}:
        raise WireError("not an inbox")
    to = _int(msg["to"], "to", 0, MAX_ID)
    if expect_to is not None and to != expect_to:
        raise WireError(f"inbox for {to} delivered to {expect_to}")
    det, bcs = msg["det"], msg["bc"]
    if not isinstance(det, list) or not isinstance(bcs, list) or len(det) > MAX_ROBOTS \
            or len(bcs) > MAX_ROBOTS:
        raise WireError("det and bc must be lists of at most MAX_ROBOTS")
    clean_det = []
    for d in det:
        if not isinstance(d, list) or len(d) != 3:
            raise WireError("a detection is [id, range, bearing]")
        clean_det.append([_int(d[0], "det id", 0, MAX_ID), _float(d[1], "range", 0.0),
                          _float(d[2], "bearing", -4.0, 4.0)])
    clean_bc = []
    for b in bcs:
        if not isinstance(b, list) or len(b) != 2:
            raise WireError("a broadcast entry is [id, broadcast]")
        clean_bc.append([_int(b[0], "bc id", 0, MAX_ID), check_broadcast(b[1])])
    return {
        "to": to,
        "seq": _int(msg["seq"], "seq", 0, 2**62),
        "tick": _int(msg["tick"], "tick", 0, 2**62),
        "t": _float(msg["t"], "t", 0.0),
        "heading": _float(msg["heading"], "heading", -4.0, 4.0),
        "det": clean_det,
        "bc": clean_bc,
    }
