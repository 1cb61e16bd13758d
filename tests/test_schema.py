"""The field tables of wire/schema.py agree with the TypedDicts, the decoders and the docs.

The hot-path decoders of wire/messages.py are hand-written for speed; here every bound of
every table is probed against them: the bounds are accepted, one step beyond is refused.
"""

from __future__ import annotations

import math
from typing import Any, Literal, get_type_hints

import msgpack
import numpy as np
import pytest

from wire import docs, schema, types
from wire.messages import (
    WireError,
    encode,
    encode_inbox,
    encode_outbox,
    encode_truth,
    inbox_message,
    outbox_rows,
    read_inbox,
    read_outbox,
    read_truth,
)
from wire.schema import Field
from wire.status import decode_status, encode_status

ANNOTATION = {"int": int, "float": float, "float|null": float | None, "bool": bool, "str": str,
              "list[float]": list[float], "list[float]|null": list[float] | None,
              "list[int]": list[int], "object": dict[str, Any], "list": list[list[Any]],
              "broadcast": types.Broadcast, "telemetry": types.Telemetry}


def bcast(**over: Any) -> dict[str, Any]:
    bc = {"role": "follower", "heading": 0.5, "side": 1, "lh": 1.2, "lseq": 10, "hops": 2,
          "target": 3, "tdist": 1.1, "prog": 2.0, "formed": True, "lx": 1.0, "ly": -2.0,
          "epoch": 0, "lid": 0, "cand": -1, "crank": -1, "chain": 0, "wll": -1, "wlr": -1}
    bc.update(over)
    return bc


def outbox(**over: Any) -> Any:
    out = {"id": 4, "seq": 7, "tick": 6, "cmd": [0.2, -0.1], "bc": bcast(),
           "tel": {"e": [0.1, 0.0, 0.0], "gains": [0.0] * 9, "fbest": 0.1, "fmean": 0.2}}
    out.update(over)
    return out


STATUS_EXAMPLES: dict[str, dict[str, Any]] = {
    "ready": {"ready_s": 0.42},
    "progress": {"step": 11, "steps": 100, "sim_time_s": 1.1, "mean_error_m": 0.3,
                 "ticks_per_s": 250.0, "late_ticks": 0},
    "fault": {"step": 30, "t_s": 3.0, "kind": "crash", "ids": [0], "fault": 0,
              "detail": {"remove": False, "leader": True, "signalled": True}},
    "done": {"steps": 100, "interrupted": False},
    "failed": {"reason": "robots [3] not ready", "missing": [3]},
    "controller_error": {"id": 3, "tick": 12, "reason": "step: ctl.py:9: KeyError: 'y'"},
}


def _names(fields: tuple[Field, ...]) -> list[str]:
    return [f.name for f in fields]


@pytest.mark.parametrize(("typed", "table"), [
    (types.Broadcast, schema.BROADCAST), (types.Telemetry, schema.TELEMETRY),
    (types.Outbox, schema.OUTBOX), (types.Inbox, schema.INBOX)])
def test_typeddicts_match_the_tables(typed: type, table: tuple[Field, ...]) -> None:
    hints = get_type_hints(typed)
    assert list(hints) == _names(table)
    assert hints == {f.name: ANNOTATION[f.type] for f in table}


@pytest.mark.parametrize("event", schema.STATUS_EVENTS)
def test_status_typeddicts_match_the_tables(event: str) -> None:
    hints = get_type_hints(types.STATUS_TYPES[event])
    fields = schema.STATUS[event]
    assert hints == {"event": Literal[event], **{f.name: ANNOTATION[f.type] for f in fields}}
    assert set(schema.STATUS) == set(schema.STATUS_EVENTS) == set(types.STATUS_TYPES)


def test_truth_typeddict_is_what_read_truth_returns() -> None:
    outs = {i: outbox(id=i) for i in range(3)}
    data = encode_truth(5, 0.5, np.zeros((3, 3)), [0, 1, 2], outbox_rows(outs),
                        [[1], [], [0, 1]], [1, 2, 3, 4, 5], 0.1, [])
    assert set(read_truth(data, 3)) == set(get_type_hints(types.Truth))
    assert set(msgpack.unpackb(data)) == {"schema", "kind", *_names(schema.TRUTH)}


def _edges(f: Field) -> tuple[list[Any], list[Any]]:
    """(values the table allows, values just beyond it) for one field."""
    if f.type == "bool":
        return [True, False], [1, None]
    if f.type == "str":
        return list(f.choices), ["king", 1]
    assert f.lo is not None and f.hi is not None, f.name
    if f.type == "int":
        return [int(f.lo), int(f.hi)], [int(f.lo) - 1, int(f.hi) + 1, float(f.lo), True]
    ok: list[Any] = [float(f.lo), float(f.hi)]
    bad: list[Any] = [math.nextafter(f.lo, -math.inf), math.nextafter(f.hi, math.inf),
                      math.nan, "1.0"]
    if f.type == "float|null":
        ok.append(None)
    return ok, bad


def _consistent_bc(name: str, v: Any) -> dict[str, Any]:
    """A broadcast with field `name` = v and the fields tied to it made consistent."""
    none = v is None or (type(v) is int and v == -1)
    bc = bcast()
    if name in ("lh", "lx", "ly", "lseq", "lid") and none:
        bc.update(lh=None, lx=None, ly=None, lseq=-1, lid=-1)
    if name in ("cand", "crank"):
        bc.update(cand=-1 if none else 0, crank=-1 if none else 0)
    bc[name] = v
    return bc


def _accepts(decode: Any, data_of: Any, v: Any) -> bool:
    try:
        decode(data_of(v))
    except WireError:
        return False
    return True


def _probe(f: Field, decode: Any, data_of: Any) -> None:
    ok, bad = _edges(f)
    for v in ok:
        assert _accepts(decode, data_of, v), (f.name, v)
    for v in bad:
        assert not _accepts(decode, data_of, v), (f.name, v)


@pytest.mark.parametrize("f", schema.BROADCAST, ids=_names(schema.BROADCAST))
def test_broadcast_bounds_are_the_decoders(f: Field) -> None:
    _probe(f, read_outbox, lambda v: encode_outbox(outbox(bc=_consistent_bc(f.name, v))))


@pytest.mark.parametrize("f", [f for f in schema.OUTBOX if f.type in ("int", "list[float]")],
                         ids=lambda f: f.name)
def test_outbox_bounds_are_the_decoders(f: Field) -> None:
    n = f.length or 0
    if f.type == "int":
        _probe(f, read_outbox, lambda v: encode_outbox(outbox(**{f.name: v})))
    else:  # each element, and the length
        _probe(Field(f.name, "float", f.lo, f.hi), read_outbox,
               lambda v: encode_outbox(outbox(**{f.name: [v] * n})))
        assert not _accepts(read_outbox, lambda v: encode_outbox(outbox(**{f.name: v})),
                            [0.0] * (n + 1))


@pytest.mark.parametrize("f", schema.TELEMETRY, ids=_names(schema.TELEMETRY))
def test_telemetry_bounds_are_the_decoders(f: Field) -> None:
    def data_of(v: Any) -> bytes:
        return encode_outbox(outbox(tel={**outbox()["tel"], f.name: v}))

    if f.length is None:
        _probe(f, read_outbox, data_of)
        return
    _probe(Field(f.name, "float", f.lo, f.hi), read_outbox, lambda v: data_of([v] * f.length))
    assert _accepts(read_outbox, data_of, None)
    assert not _accepts(read_outbox, data_of, [0.0] * (f.length - 1))


def _inbox(**over: Any) -> bytes:
    args = {"to": 4, "seq": 6, "tick": 6, "t": 0.6, "heading": 0.3,
            "det": [[1, 2.0, 0.5]], "bc": [[1, bcast()]], **over}
    return encode(inbox_message(**args))


@pytest.mark.parametrize("f", [f for f in schema.INBOX if f.type != "list"],
                         ids=lambda f: f.name)
def test_inbox_bounds_are_the_decoders(f: Field) -> None:
    _probe(f, read_inbox, lambda v: _inbox(**{f.name: v}))


@pytest.mark.parametrize("f", schema.DETECTION, ids=_names(schema.DETECTION))
def test_detection_bounds_are_the_decoders(f: Field) -> None:
    k = _names(schema.DETECTION).index(f.name)
    row = [1, 2.0, 0.5]
    _probe(f, read_inbox, lambda v: _inbox(det=[row[:k] + [v] + row[k + 1:]]))


def test_inbox_lists_are_capped() -> None:
    cap = next(f for f in schema.INBOX if f.name == "det").max_len
    assert cap is not None
    many = [[1, 2.0, 0.5]] * (cap + 1)
    with pytest.raises(WireError):
        read_inbox(encode_inbox(4, 6, 6, 0.6, 0.3, many, [], {}))


@pytest.mark.parametrize(("event", "f"), [(e, f) for e, fs in schema.STATUS.items()
                                          for f in fs if f.type not in ("object",)],
                         ids=lambda x: x if isinstance(x, str) else x.name)
def test_status_bounds_are_the_decoders(event: str, f: Field) -> None:
    def data_of(v: Any) -> bytes:
        import json

        return json.dumps({"event": event, **STATUS_EXAMPLES[event], f.name: v}).encode()

    if f.type == "list[int]":
        _probe(Field(f.name, "int", f.lo, f.hi), decode_status, lambda v: data_of([v]))
        if f.max_len is not None:
            assert not _accepts(decode_status, data_of, [0] * (f.max_len + 1))
        return
    if f.type == "str" and not f.choices:
        assert f.max_len is not None
        assert _accepts(decode_status, data_of, "x" * f.max_len)
        assert not _accepts(decode_status, data_of, "x" * (f.max_len + 1))
        return
    _probe(f, decode_status, data_of)


def test_fault_event_kinds_are_the_fault_runners() -> None:
    """Every event kind world.faults can produce is one decode_status accepts."""
    from model.faultplan import (
        KINDS,
        Actuation,
        Bias,
        Drop,
        Dropout,
        FaultPlan,
        Latency,
        Noise,
        Partition,
        Pause,
    )
    from world.faults import _actions

    plan = FaultPlan((Pause(1, (1,), until=2), Drop(1, 0.1, until=2), Latency(1, 1, until=2),
                      Partition(1, ((0,), (1,)), until=2), Noise(1, 0.1, until=2),
                      Bias(1, 0.1, until=2), Dropout(1, 0.1, until=2),
                      Actuation(1, 0.1, until=2)))
    kinds = set(KINDS) | {a.kind for a in _actions(plan)}
    assert kinds == set(schema.FAULT_EVENT_KINDS)


def test_docs_are_generated_from_the_tables() -> None:
    text = docs.DOCS.read_text()
    assert docs.spliced(text) == text, "run: python3 -m wire.docs --write-docs"
    assert docs.main(["--check-docs"]) == 0


def test_status_examples_round_trip() -> None:
    for event, fields in STATUS_EXAMPLES.items():
        assert decode_status(encode_status(event, **fields)) == {"event": event, **fields}
