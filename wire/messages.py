"""The messages of a tick as msgpack maps: one encode/decode pair each, strictly checked.

    outbox  robot i -> world, one per tick: command, broadcast, telemetry
            `encode_outbox` / `read_outbox` (-> wire.types.Outbox)
    inbox   world -> robot i, one per tick: detections and the neighbours' broadcasts
            `encode_inbox` / `read_inbox` (-> Inbox)
    world/tick  world -> recorder and observers: the ground truth of a tick, binary arrays
            `encode_truth` / `read_truth` (-> Truth)
(world/status is JSON: wire/status.py.) Every field, its bounds and unit are in the tables of
wire/schema.py, which docs/protocol.md is generated from. `decode_outbox`, `decode_inbox` and
`decode_truth` are the same decoders typed as plain dicts, for callers not yet on the
TypedDicts.

Decoding checks size, types, ranges and finite values and raises WireError; callers count
and drop. Encoding is deterministic (same dict, same bytes). The hot-path checks stay written
out by hand (they run per robot per tick); tests/test_schema.py probes every bound of the
tables against them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, cast

import msgpack
import numpy as np

from wire.schema import (
    ANGLE_ABS,
    BROADCAST,
    INBOX,
    LIMIT_ABS,
    MAX_ID,
    MAX_MESSAGE_BYTES,
    MAX_ROBOTS,
    MAX_TRUTH_BYTES,
    OUT_ROW,
    OUTBOX,
    ROLES,
    SCHEMA_VERSION,
    SEQ_MAX,
    TELEMETRY,
    TRUTH,
    USER_BC_MAX_BYTES,
    USER_BROADCAST,
    USER_NAME_MAX,
    USER_TEL_MAX,
    USER_VALUES_MAX,
)
from wire.types import Broadcast, Inbox, Outbox, Telemetry, Truth

__all__ = ["ANGLE_ABS", "LIMIT_ABS", "MAX_ID", "MAX_MESSAGE_BYTES", "MAX_ROBOTS",
           "MAX_TRUTH_BYTES", "ROLES", "SCHEMA_VERSION"]  # re-exported from wire.schema
TEL_FIELDS = frozenset(f.name for f in TELEMETRY)
_OUT_KEYS = frozenset({"schema", "kind", *(f.name for f in OUTBOX)})
_IN_KEYS = frozenset({"schema", "kind", *(f.name for f in INBOX)})


class WireError(ValueError):
    """A message that is malformed, of another schema, out of range or not finite."""


_local = threading.local()  # one msgpack Packer per thread (a Packer is not thread-safe)


def encode(msg: Any) -> bytes:
    """msgpack bytes of msg, as msgpack.packb(msg, use_bin_type=True) gives them, from a
    Packer kept per thread: packb builds a Packer and its buffer on every call, which cost
    2-5 us a call in the world at N = 201 (over 1,600 encodes a tick)."""
    try:
        return _local.packer.pack(msg)  # type: ignore[no-any-return]
    except AttributeError:
        _local.packer = msgpack.Packer(use_bin_type=True)
        return _local.packer.pack(msg)  # type: ignore[no-any-return]


def _unpack(data: bytes, max_bytes: int = MAX_MESSAGE_BYTES, max_bin_len: int = 0
            ) -> dict[str, Any]:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError("payload is not bytes")
    if len(data) > max_bytes:
        raise WireError(f"message of {len(data)} bytes exceeds {max_bytes}")
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=max_bin_len,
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


_BC_KIND = {"float": "f", "float|null": "of", "int": "i", "bool": "b", "str": "r"}
# Broadcast fields: (kind, lo, hi), from schema.BROADCAST. Kinds: f float, of optional float,
# i int, b bool, r role. A flat dict: check_broadcast runs once per broadcast received.
BC_SPEC: dict[str, tuple[str, float, float]] = {
    f.name: (_BC_KIND[f.type], f.lo or 0, f.hi or 0) for f in BROADCAST}
_BC_KEYS = frozenset(BC_SPEC)


def _broadcast_checker() -> Any:
    """check_broadcast, generated from BC_SPEC: one straight-line test per field, in the
    table's order, with the same fallbacks and messages as a loop over the table (the loop
    cost ~10 us per broadcast, and every robot checks every broadcast it hears each tick)."""
    lines = ["def check_broadcast(bc):",
             "    if type(bc) is not dict or bc.keys() != _BC_KEYS:",
             "        raise WireError('broadcast has the wrong fields')"]
    for name, (kind, lo, hi) in BC_SPEC.items():
        v, a = f"bc[{name!r}]", f"{name!r}, {lo!r}, {hi!r}"
        lines += {
            "f": [f"    v = {v}", f"    if type(v) is not float or not {lo!r} <= v <= {hi!r}:",
                  f"        {v} = _float(v, {a})"],
            "of": [f"    v = {v}", "    if v is not None and (type(v) is not float or not "
                   f"{lo!r} <= v <= {hi!r}):", f"        {v} = _float(v, {a})"],
            "i": [f"    v = {v}", f"    if type(v) is not int or not {int(lo)} <= v <= {int(hi)}:",
                  f"        _int(v, {name!r}, {int(lo)}, {int(hi)})"],
            "b": [f"    if type({v}) is not bool:", f"        _bool({v}, {name!r})"],
            "r": [f"    if {v} not in ROLES:", "        raise WireError('broadcast role unknown')"],
        }[kind]
    lines += ["    _check_relations(bc)", "    return bc"]
    scope = {"WireError": WireError, "_BC_KEYS": _BC_KEYS, "_float": _float, "_int": _int,
             "_bool": _bool, "ROLES": ROLES, "_check_relations": _check_relations}
    exec(compile("\n".join(lines), "<check_broadcast>", "exec"), scope)  # noqa: S102
    return scope["check_broadcast"]


def _check_relations(bc: dict[str, Any]) -> None:
    lh = bc["lh"]
    if (lh is None) != (bc["lx"] is None) or (lh is None) != (bc["ly"] is None):
        raise WireError("lh, lx and ly must be all null or all numbers")
    if (lh is None) != (bc["lseq"] == -1):
        raise WireError("lseq must be -1 exactly when lh is null")
    if (lh is None) != (bc["lid"] == -1):
        raise WireError("lid must be -1 exactly when lh is null")
    if (bc["cand"] == -1) != (bc["crank"] == -1):
        raise WireError("cand and crank must be -1 together")


def check_broadcast_loop(bc: Any) -> Broadcast:
    """The reference check_broadcast: a loop over BC_SPEC (tests compare the two)."""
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
    _check_relations(bc)
    return cast(Broadcast, bc)


check_broadcast: Callable[[Any], Broadcast] = _broadcast_checker()
"""Validate a broadcast map in place (ints standing for floats become floats)."""


_USER_BC_KEYS = frozenset(f.name for f in USER_BROADCAST)
_USER_TEL_KEYS = TEL_FIELDS | {"u"}


def check_user_broadcast(bc: Any) -> dict[str, Any]:
    """Validate a user controller's broadcast envelope (schema.USER_BROADCAST) in place:
    the declared role, side and target, the fixed epoch/lid/cand, and `u`, a map with str
    keys of at most USER_BC_MAX_BYTES bytes encoded."""
    if type(bc) is not dict or bc.keys() != _USER_BC_KEYS:
        raise WireError("user broadcast has the wrong fields")
    if bc["role"] not in ROLES:
        raise WireError("broadcast role unknown")
    _int(bc["side"], "side", -1, 1)
    _int(bc["target"], "target", -1, MAX_ID)
    _int(bc["epoch"], "epoch", 0, 0)
    _int(bc["lid"], "lid", -1, MAX_ID)
    _int(bc["cand"], "cand", -1, -1)
    check_user_map(bc["u"])
    return bc  # type: ignore[no-any-return]


def check_user_map(u: Any) -> bytes:
    """A user broadcast map (str keys, msgpack types); returns its encoding, at most
    USER_BC_MAX_BYTES bytes. Raises WireError naming what is wrong."""
    if type(u) is not dict or not all(type(k) is str for k in u):
        raise WireError("a user broadcast must be a map with str keys")
    try:
        data = encode(u)
    except (TypeError, ValueError, OverflowError) as exc:
        raise WireError(f"user broadcast is not msgpack-serialisable: {exc}") from None
    if len(data) > USER_BC_MAX_BYTES:
        raise WireError(f"user broadcast of {len(data)} bytes exceeds {USER_BC_MAX_BYTES}")
    return data


def check_user_telemetry(u: Any) -> dict[str, float]:
    """A user controller's telemetry: at most USER_TEL_MAX finite numbers by str names of at
    most USER_NAME_MAX characters (ints become floats)."""
    if type(u) is not dict or len(u) > USER_TEL_MAX:
        raise WireError(f"user telemetry must be a map of at most {USER_TEL_MAX} numbers")
    out = {}
    for k, v in u.items():
        if type(k) is not str or not 0 < len(k) <= USER_NAME_MAX:
            raise WireError(f"user telemetry names are str of 1..{USER_NAME_MAX} characters")
        out[k] = _float(v, f"telemetry {k}")
    return out


def _check_user_tel(tel: Any) -> dict[str, Any]:
    if not isinstance(tel, dict) or tel.keys() != _USER_TEL_KEYS:
        raise WireError("user telemetry has the wrong fields")
    if any(tel[k] is not None for k in TEL_FIELDS):
        raise WireError("a user outbox's e, gains, fbest and fmean are null")
    return {**tel, "u": check_user_telemetry(tel["u"])}


def _check_tel(tel: Any) -> Telemetry:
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


def encode_outbox(out: Outbox) -> bytes:
    """The bytes of a robot's outbox (the pair of `read_outbox`)."""
    return encode({"schema": SCHEMA_VERSION, "kind": "out", **out})


def decode_outbox(data: bytes, expect_id: int | None = None, user: bool = False
                  ) -> dict[str, Any]:
    """`read_outbox`, typed as a plain dict for the callers not yet on `Outbox`."""
    return cast(dict[str, Any], read_outbox(data, expect_id, user))


def read_outbox(data: bytes, expect_id: int | None = None, user: bool = False) -> Outbox:
    """Decode and check a robot's outbox; `expect_id` rejects a message claiming another id.
    `user`: a run of a user controller, whose broadcast is the USER_BROADCAST envelope and
    whose telemetry has `u` (any other form is refused: one run uses one form)."""
    msg = _unpack(data)
    if msg.get("kind") != "out" or msg.keys() != _OUT_KEYS:
        raise WireError("not an outbox")
    rid = _int(msg["id"], "id", 0, MAX_ID)
    if expect_id is not None and rid != expect_id:
        raise WireError(f"outbox for id {rid} on the key of robot {expect_id}")
    return {
        "id": rid,
        "seq": _int(msg["seq"], "seq", 0, SEQ_MAX),
        "tick": _int(msg["tick"], "tick", 0, SEQ_MAX),
        "cmd": _floats(msg["cmd"], "cmd", 2),
        "bc": check_user_broadcast(msg["bc"]) if user  # type: ignore[typeddict-item]
        else check_broadcast(msg["bc"]),
        "tel": _check_user_tel(msg["tel"]) if user  # type: ignore[typeddict-item]
        else _check_tel(msg["tel"]),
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
    return encode_inbox_entries(to, seq, tick, t, heading, det,
                                [bc_entry(j, bc_bytes[j]) for j in bc_ids])


def bc_entry(j: int, bc: bytes) -> bytes:
    """One pre-encoded entry [j, broadcast] of an inbox's "bc" list, from encode(bc)."""
    return b"\x92" + encode(j) + bc


# the inbox map's fixed keys, pre-encoded in the order of inbox_message (a fixmap of 9)
_IN_HEAD = b"\x89" + b"".join(encode(x) for x in ("schema", SCHEMA_VERSION, "kind", "in", "to"))
_IN_KEYS_ENC = [encode(k) for k in ("seq", "tick", "t", "heading", "det", "bc")]


def encode_inbox_entries(to: int, seq: int, tick: int, t: float, heading: float,
                         det: list[Any], entries: list[bytes]) -> bytes:
    """`encode_inbox` with each broadcast entry given as `bc_entry` bytes (the world makes
    one per sender per tick); det may hold tuples (msgpack writes them as arrays). The
    keys are pre-encoded; each value is one msgpack encode."""
    k = _IN_KEYS_ENC
    return b"".join((_IN_HEAD, encode(to), k[0], encode(seq), k[1], encode(tick), k[2],
                     encode(t), k[3], encode(heading), k[4], encode(det), k[5],
                     _array_header(len(entries)), *entries))


def decode_inbox(data: bytes, expect_to: int | None = None,
                 check_content: bool = True, user: bool = False) -> dict[str, Any]:
    """`read_inbox`, typed as a plain dict for the callers not yet on `Inbox`."""
    return cast(dict[str, Any], read_inbox(data, expect_to, check_content, user))


def read_inbox(data: bytes, expect_to: int | None = None, check_content: bool = True,
               user: bool = False) -> Inbox:
    """Decode and check an inbox (the pair of `encode_inbox`). check_content=False skips
    the per-detection and per-broadcast checks: only for bytes the caller's own world just
    encoded (the in-process engine), whose broadcasts `read_outbox` already checked on their
    way in. `user`: the broadcasts are user envelopes (`check_user_broadcast`)."""
    msg = _unpack(data)
    if msg.get("kind") != "in" or msg.keys() != _IN_KEYS:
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
        if user:
            check_user_broadcast(e[1])
        else:
            check_broadcast(e[1])
    return {
        "to": to,
        "seq": _int(msg["seq"], "seq", 0, SEQ_MAX),
        "tick": _int(msg["tick"], "tick", 0, SEQ_MAX),
        "t": _float(msg["t"], "t", 0.0),
        "heading": _float(msg["heading"], "heading", -ANGLE_ABS, ANGLE_ABS),
        "det": det,
        "bc": bcs,
    }


TRUTH_FIELDS = frozenset({"schema", "kind", *(f.name for f in TRUTH)})
TRUTH_COUNTERS = ("sent", "delivered", "late", "invalid", "missed")  # world.node.Counters
OUT_ROW_FIELDS = tuple(f.name for f in OUT_ROW)


def outbox_rows(outs: dict[int, dict[str, Any]]) -> Any:
    """The outboxes integrated at a tick as a float array (len(outs), OUT_ROW_FIELDS), sorted
    by id; NaN for absent gains and fitness. What the recording needs of an outbox, in a form
    that crosses the bus as one binary blob (decoding dicts cost ~10 us per robot)."""
    nan = float("nan")
    rows = []
    for i in sorted(outs):
        o = outs[i]
        bc, tel = o["bc"], o["tel"]
        g = tel["gains"] or (nan,) * 9
        rows.append((i, 1.0 if bc["role"] == "leader" else 0.0, bc["side"], bc["target"],
                     *o["cmd"], *g, nan if tel["fbest"] is None else tel["fbest"],
                     nan if tel["fmean"] is None else tel["fmean"], bc["epoch"]))
    return np.array(rows, dtype="<f8").reshape(-1, len(OUT_ROW_FIELDS))


def user_values(outs: dict[int, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per robot (id as a str), the numbers a user controller's outbox carries, for the
    recording: its broadcast's number and bool fields as `broadcast/NAME` and its telemetry
    as `telemetry/NAME`, at most USER_VALUES_MAX (the first by name). {} for paper outboxes."""
    out: dict[str, dict[str, float]] = {}
    for i, o in outs.items():
        u = o["bc"].get("u")
        if u is None:
            continue
        vals = {f"broadcast/{k}": float(v) for k, v in u.items()
                if type(v) in (int, float, bool) and len(k) <= USER_NAME_MAX}
        vals.update({f"telemetry/{k}": v for k, v in o["tel"]["u"].items()})
        out[str(i)] = {k: vals[k] for k in sorted(vals)[:USER_VALUES_MAX]}
    return out


def _check_user_values(u: Any, n: int) -> dict[int, dict[str, float]]:
    if type(u) is not dict:
        raise WireError("user must be a map")
    out = {}
    for k, vals in u.items():
        if type(k) is not str or not k.isdigit() or not int(k) < n or type(vals) is not dict \
                or len(vals) > USER_VALUES_MAX:
            raise WireError("user must map robot ids to at most USER_VALUES_MAX numbers")
        out[int(k)] = {str(name): float(v) for name, v in vals.items()
                       if type(name) is str and type(v) in (int, float)}
    return out


def truth_message(tick: int, t: float, poses: Any, alive: Any, rows: Any,
                  det: list[list[int]], msgs: list[int], wall_s: float,
                  absent: list[int] | None = None,
                  user: dict[str, dict[str, float]] | None = None) -> bytes:
    """world/tick: the ground truth of tick k for observers and the recorder: poses before
    the tick's move (float64 N x 3), the outboxes integrated at it (`outbox_rows`), the ids
    whose broadcast each inbox of the tick carried, after any link faults (int32,
    concatenated, with per-robot counts `det_n`), the world's cumulative message counters
    TRUTH_COUNTERS, seconds since tick 0, and the robots whose bodies are not in the world
    (`absent`: taken out by a crash, or not arrived yet)."""
    return encode({"schema": SCHEMA_VERSION, "kind": "tick", "tick": tick, "t": t,
                   "poses": np.ascontiguousarray(poses, dtype="<f8").tobytes(),
                   "alive": sorted(alive), "outs": rows.astype("<f8").tobytes(),
                   "det": np.array([j for d in det for j in d], dtype="<i4").tobytes(),
                   "det_n": np.array([len(d) for d in det], dtype="<i4").tobytes(),
                   "msgs": msgs, "wall_s": wall_s, "absent": sorted(absent or []),
                   "user": user or {}})


encode_truth = truth_message  # the pair of read_truth


def decode_truth(data: bytes, n: int) -> dict[str, Any]:
    """`read_truth`, typed as a plain dict for the callers not yet on `Truth`."""
    return cast(dict[str, Any], read_truth(data, n))


def read_truth(data: bytes, n: int) -> Truth:
    """Decode and check a world/tick message of a run of n robots: shapes, ids in range,
    finite poses; `det` comes back as one id list per robot."""
    msg = _unpack(data, MAX_TRUTH_BYTES, max_bin_len=MAX_TRUTH_BYTES)
    if msg.get("kind") != "tick" or set(msg) != TRUTH_FIELDS:
        raise WireError("not a world tick")
    blobs = [msg[k] for k in ("poses", "outs", "det", "det_n")]
    if not all(type(b) is bytes for b in blobs) or len(blobs[0]) != n * 24 \
            or len(blobs[1]) % (8 * len(OUT_ROW_FIELDS)) or len(blobs[3]) != n * 4 \
            or len(blobs[2]) % 4:
        raise WireError(f"a world tick of {n} robots has arrays of the wrong sizes")
    poses = np.frombuffer(blobs[0], dtype="<f8").reshape(n, 3)
    rows = np.frombuffer(blobs[1], dtype="<f8").reshape(-1, len(OUT_ROW_FIELDS))
    ids, counts = np.frombuffer(blobs[2], "<i4"), np.frombuffer(blobs[3], "<i4")
    if not np.isfinite(poses).all() or np.abs(poses).max(initial=0.0) > LIMIT_ABS:
        raise WireError("poses must be finite")
    rid = rows[:, 0]
    ri = rid.astype(np.int64) if np.isfinite(rid).all() else np.full(len(rid), -1)
    if len(rows) > n or (len(ri) and (ri.min() < 0 or ri.max() >= n or (ri != rid).any()
                                      or np.bincount(ri).max() > 1)):
        raise WireError("outbox rows need distinct ids below n")
    if not np.isfinite(rows[:, 1:6]).all() or np.abs(rows[:, 1:6]).max(initial=0.0) > MAX_ID:
        raise WireError("outbox rows: role, side, target and command must be finite")
    ep = rows[:, len(OUT_ROW_FIELDS) - 1]
    if not np.isfinite(ep).all() or (ep != np.round(ep)).any() \
            or np.abs(ep).max(initial=0.0) > 2**31:
        raise WireError("outbox rows: the epoch must be an integer")
    if (counts < 0).any() or counts.sum() != len(ids) or (len(ids) and (ids.min() < 0
                                                                     or ids.max() >= n)):
        raise WireError("det must list robot ids below n")
    msgs, alive, absent = msg["msgs"], msg["alive"], msg["absent"]
    if type(msgs) is not list or len(msgs) != len(TRUTH_COUNTERS) or type(alive) is not list \
            or not all(type(i) is int and 0 <= i < n for i in alive):
        raise WireError("msgs must be the world's counters and alive a list of ids")
    if type(absent) is not list or not all(type(i) is int and 0 <= i < n for i in absent):
        raise WireError("absent must be a list of robot ids")
    present = np.ones(n, dtype=bool)
    present[absent] = False
    flat, ends = ids.tolist(), np.cumsum(counts).tolist()
    return {
        "tick": _int(msg["tick"], "tick", 0, SEQ_MAX),
        "t": _float(msg["t"], "t", 0.0),
        "poses": poses,
        "alive": alive,
        "present": present,
        "rows": rows,
        "det": [flat[b - c:b] for b, c in zip(ends, counts.tolist(), strict=True)],
        "msgs": [_int(c, "counter", 0, SEQ_MAX) for c in msgs],
        "wall_s": _float(msg["wall_s"], "wall_s", 0.0),
        "user": _check_user_values(msg["user"], n),
    }
