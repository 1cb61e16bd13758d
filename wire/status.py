"""world/status: the world's ready, progress, fault, done and failed reports, as JSON maps;
and robot/i/status, where a robot process reports its controller's failure
("controller_error", the same encoding).

One map per report, `{"event": E, ...}` with exactly the fields of E's table in
wire/schema.py (STATUS). Anyone on the bus may publish on the key (docs/faults.md), so a
reader decodes with `decode_status`, which checks everything and raises only WireError.
The bytes are what `json.dumps({"event": E, **fields})` gives, so readers that parse the
JSON themselves keep working.
"""

from __future__ import annotations

import json
import math
from typing import Any, cast

from wire.messages import WireError
from wire.schema import MAX_STATUS_BYTES, STATUS, Field
from wire.types import Status

# exit codes of a robot process (agents/node.py) the launcher names (launcher/spawn.py)
EXIT_IDLE = 3  # no inbox and no world status for --idle-timeout seconds
EXIT_CONTROLLER_ERROR = 4  # its controller raised or returned what the API refuses; it
# published a "controller_error" status first (agents/api.py, docs/controllers.md)
EXIT_NAMES = {EXIT_IDLE: "idle timeout", EXIT_CONTROLLER_ERROR: "controller error"}


def encode_status(event: str, **fields: Any) -> bytes:
    """The bytes of a status report; raises WireError if they would not decode (a typo in
    a field name, a NaN), so the world never publishes what its readers drop."""
    try:
        data = json.dumps({"event": event, **fields}, allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise WireError(f"status {event!r} is not JSON: {exc}") from None
    decode_status(data)
    return data


def _reject_constant(name: str) -> None:
    raise WireError(f"{name} is not a JSON number")  # NaN, Infinity, -Infinity


def decode_status(data: bytes) -> Status:
    """Decode and check a status report: size, JSON, a known event, its exact field set,
    types (bool is not an int), ranges and finite numbers."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError("payload is not bytes")
    if len(data) > MAX_STATUS_BYTES:
        raise WireError(f"status of {len(data)} bytes exceeds {MAX_STATUS_BYTES}")
    try:
        msg = json.loads(bytes(data), parse_constant=_reject_constant)
    except (ValueError, RecursionError):  # JSONDecodeError and UnicodeDecodeError included
        raise WireError("status is not JSON") from None
    if type(msg) is not dict:
        raise WireError("status is not a map")
    event = msg.get("event")
    fields = STATUS.get(event) if type(event) is str else None
    if fields is None:
        raise WireError(f"unknown status event {event!r}")
    if msg.keys() != {"event", *(f.name for f in fields)}:
        raise WireError(f"status {event!r} has the wrong fields")
    for f in fields:
        msg[f.name] = check_field(f, msg[f.name])
    return cast(Status, msg)


def check_field(f: Field, v: Any) -> Any:
    """`v` checked against its table entry (ints standing for floats become floats)."""
    check = _CHECKS.get(f.type)
    if check is None:
        raise WireError(f"{f.name}: no check for type {f.type}")  # a table bug
    return check(f, v)


def _int(f: Field, v: Any) -> int:
    if type(v) is not int or (f.lo is not None and v < f.lo) or (f.hi is not None
                                                                  and v > f.hi):
        raise WireError(f"{f.name} must be an int in [{f.lo}, {f.hi}]")
    return v


def _float(f: Field, v: Any) -> float:
    lo = -math.inf if f.lo is None else f.lo
    hi = math.inf if f.hi is None else f.hi
    if type(v) not in (int, float) or not math.isfinite(v) or not lo <= v <= hi:
        raise WireError(f"{f.name} must be a finite number in [{lo}, {hi}]")
    return float(v)


def _opt_float(f: Field, v: Any) -> float | None:
    return None if v is None else _float(f, v)


def _bool(f: Field, v: Any) -> bool:
    if type(v) is not bool:
        raise WireError(f"{f.name} must be a bool")
    return v


def _str(f: Field, v: Any) -> str:
    if type(v) is not str or (f.choices and v not in f.choices) \
            or (f.max_len is not None and len(v) > f.max_len):
        raise WireError(f"{f.name} must be a string" + (f" in {f.choices}" if f.choices
                                                          else f" of <= {f.max_len} chars"))
    return v


def _ints(f: Field, v: Any) -> list[int]:
    if type(v) is not list or (f.max_len is not None and len(v) > f.max_len) \
            or (f.length is not None and len(v) != f.length):
        raise WireError(f"{f.name} must be a list of ids")
    return [_int(f, x) for x in v]


def _object(f: Field, v: Any) -> dict[str, Any]:
    if type(v) is not dict:
        raise WireError(f"{f.name} must be a map")
    return v


_CHECKS = {"int": _int, "float": _float, "float|null": _opt_float, "bool": _bool, "str": _str,
           "list[int]": _ints, "object": _object}
