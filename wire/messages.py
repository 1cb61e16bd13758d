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
            "formed": bool, tracking its slot closely (the leader: always),
            "epoch": leadership epoch of the claim held or relayed, "lid": that leader's id
            (-1 none), "cand", "crank": candidate supported in an election and its rank
            (-1 both outside an election)}
(docs/protocol.md has every field).

Decoding checks size, types, ranges and finite values and raises WireError; callers count
and drop. Encoding is deterministic (same dict, same bytes).
"""

from __future__ import annotations

from typing import Any

import msgpack

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 256 * 1024  # ~40x the largest honest inbox at N = 101 all in range
MAX_ROBOTS = 4096
MAX_ID = 65535
ROLES = ("leader", "follower")
TEL_FIELDS = {"e", "gains", "fbest", "fmean"}
LIMIT_ABS = 1e9  # any float beyond this is nonsense for this world


class WireError(ValueError):
    """A message that is malformed, of another schema, out of range or not finite."""


def encode(msg: Any) -> bytes:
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
    if type(v) is not int or not lo <= v <= hi:  # bool is not int here: type(), not isinstance
        raise WireError(f"{name} must be an int in [{lo}, {hi}]")
    return v


def _float(v: Any, name: str, lo: float = -LIMIT_ABS, hi: float = LIMIT_ABS) -> float:
    """A finite number in [lo, hi] (NaN fails the comparison, inf the finite bounds)."""
    if type(v) is float:
        if lo <= v <= hi:
            return v
    elif type(v) is int and lo <= v <= hi:
        return float(v)
    raise WireError(f"{name} must be a finite number in [{lo}, {hi}]")


def _bool(v: Any, name: str) -> bool:
    if type(v) is not bool:
        raise WireError(f"{name} must be a bool")
    return v


def _opt_float(v: Any, name: str, lo: float = -LIMIT_ABS, hi: float = LIMIT_ABS) -> float | None:
    return None if v is None else _float(v, name, lo, hi)


def _floats(v: Any, name: str, n: int) -> list[float]:
    if type(v) is not list or len(v) != n:
        raise WireError(f"{name} must be a list of {n} numbers")
    return [_float(x, name) for x in v]


ANGLE_ABS = 4.0  # headings are wrapped to [-pi, pi); anything beyond +-4 rad is not one
# Broadcast fields: (kind, lo, hi). Kinds: f float, of optional float, i int, b bool, r role.
BC_SPEC: dict[str, tuple[str, float, float]] = {
    "role": ("r", 0, 0),
    "heading": ("f", -ANGLE_ABS, ANGLE_ABS),
    "side": ("i", -1, 1),
    "lh": ("of", -ANGLE_ABS, ANGLE_ABS),
    "lseq": ("i", -1, 2**62),
    "hops": ("i", -1, MAX_ROBOTS),
    "target": ("i", -1, MAX_ID),
    "tdist": ("f", -1.0, LIMIT_ABS),
    "prog": ("f", 0.0, LIMIT_ABS),
    "formed": ("b", 0, 0),
    "lx": ("of", -LIMIT_ABS, LIMIT_ABS),
    "ly": ("of", -LIMIT_ABS, LIMIT_ABS),
    "epoch": ("i", 0, 2**31),
    "lid": ("i", -1, MAX_ID),
    "cand": ("i", -1, MAX_ID),
    "crank": ("i", -1, MAX_ROBOTS),
}
_BC_KEYS = frozenset(BC_SPEC)


def check_broadcast(bc: Any) -> dict[str, Any]:
    """Validate a broadcast map in place (ints standing for floats become floats)."""
    if type(bc) is not dict or bc.keys() != _BC_KEYS:
        raise WireError("broadcast has the wrong fields")
    for name, (kind, lo, hi) in BC_SPEC.items():
        v = bc[name]
        if kind == "f":
            if type(v) is not float or not lo <= v <= hi:
                bc[name] = _float(v, name, lo, hi)
        elif kind == "i":
            _int(v, name, int(lo), int(hi))
        elif kind == "of":
            if v is not None and (type(v) is not float or not lo <= v <= hi):
                bc[name] = _float(v, name, lo, hi)
        elif kind == "b":
            _bool(v, name)
        elif v not in ROLES:
            raise WireError("broadcast role unknown")
    relayed = (bc["lh"], bc["lx"], bc["ly"])
    if any(x is None for x in relayed) and not all(x is None for x in relayed):
        raise WireError("lh, lx and ly must be all null or all numbers")
    if (bc["lh"] is None) != (bc["lseq"] == -1):
        raise WireError("lseq must be -1 exactly when lh is null")
    if (bc["lh"] is None) != (bc["lid"] == -1):
        raise WireError("lid must be -1 exactly when lh is null")
    if (bc["cand"] == -1) != (bc["crank"] == -1):
        raise WireError("cand and crank must be -1 together")
    return bc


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


def _array_header(n: int) -> bytes:
    if n < 16:
        return bytes([0x90 | n])
    if n < 1 << 16:
        return b"\xdc" + n.to_bytes(2, "big")
    return b"\xdd" + n.to_bytes(4, "big")


def encode_inbox(to: int, seq: int, tick: int, t: float, heading: float,
                 det: list[list[Any]], bc_ids: list[int], bc_bytes: dict[int, bytes]) -> bytes:
    """The bytes of `encode(inbox_message(...))` with the broadcasts given pre-encoded
    (`encode(bc)` once per sender per tick, instead of once per recipient): the world's
    cost per tick drops from O(N * neighbours) to O(N) msgpack encodes. Decodes to the
    same dict (tests/test_wire.py)."""
    head = encode({"schema": SCHEMA_VERSION, "kind": "in", "to": to, "seq": seq,
                   "tick": tick, "t": t, "heading": heading, "det": det})
    # head is a fixmap of 8 entries (0x88); make it 9 and append "bc": [[j, bc], ...]
    parts = [b"\x89", head[1:], encode("bc"), _array_header(len(bc_ids))]
    for j in bc_ids:
        parts.append(b"\x92")
        parts.append(encode(j))
        parts.append(bc_bytes[j])
    return b"".join(parts)


def decode_inbox(data: bytes, expect_to: int | None = None,
                 check_content: bool = True) -> dict[str, Any]:
    """Decode and check an inbox. check_content=False skips the per-detection and
    per-broadcast checks: only for bytes the caller's own world just encoded (the in-process
    engine), whose broadcasts `decode_outbox` already checked on their way in."""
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
    for d in det if check_content else ():
        if type(d) is not list or len(d) != 3:
            raise WireError("a detection is [id, range, bearing]")
        j, r, b = d
        if not (type(j) is int and 0 <= j <= MAX_ID and type(r) is float
                and 0.0 <= r <= LIMIT_ABS and type(b) is float and -ANGLE_ABS <= b <= ANGLE_ABS):
            d[:] = [_int(j, "det id", 0, MAX_ID), _float(r, "range", 0.0),
                    _float(b, "bearing", -ANGLE_ABS, ANGLE_ABS)]
    for e in bcs if check_content else ():
        if type(e) is not list or len(e) != 2:
            raise WireError("a broadcast entry is [id, broadcast]")
        _int(e[0], "bc id", 0, MAX_ID)
        check_broadcast(e[1])
    return {
        "to": to,
        "seq": _int(msg["seq"], "seq", 0, 2**62),
        "tick": _int(msg["tick"], "tick", 0, 2**62),
        "t": _float(msg["t"], "t", 0.0),
        "heading": _float(msg["heading"], "heading", -ANGLE_ABS, ANGLE_ABS),
        "det": det,
        "bc": bcs,
    }
