"""world/status: round trips, the old JSON readers still read it, and hostile bytes are
rejected with WireError only (fuzzed like the msgpack decoders in tests/test_wire.py)."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_schema import STATUS_EXAMPLES

from wire import schema
from wire.messages import WireError
from wire.status import decode_status, encode_status


@pytest.mark.parametrize("event", schema.STATUS_EVENTS)
def test_bytes_are_the_old_format(event: str) -> None:
    """The world used json.dumps({"event": event, **extra}): same bytes, so readers that
    parse the JSON themselves (agents.node, launcher.spawn, world.recorder) keep working."""
    fields = STATUS_EXAMPLES[event]
    data = encode_status(event, **fields)
    assert data == json.dumps({"event": event, **fields}).encode()
    assert decode_status(data) == json.loads(data)


def test_old_readers_accept_what_it_writes() -> None:
    from launcher.spawn import _status_ok
    from world.recorder import status_event

    for event, fields in STATUS_EXAMPLES.items():
        st_ = decode_status(encode_status(event, **fields))
        assert _status_ok(st_)
        assert event == "progress" or status_event(dict(st_)) is not None


def test_ints_standing_for_floats_become_floats() -> None:
    st_ = decode_status(b'{"event": "ready", "ready_s": 1}')
    assert st_ == {"event": "ready", "ready_s": 1.0} and type(st_["ready_s"]) is float


@pytest.mark.parametrize("bad", [
    b"[not, json",
    b"[1, 2]",
    b'"ready"',
    b'{"event": "king"}',
    b'{"event": 1}',
    b'{"ready_s": 1.0}',
    b'{"event": "ready"}',  # a field missing
    b'{"event": "ready", "ready_s": 1.0, "extra": 1}',
    b'{"event": "ready", "ready_s": NaN}',
    b'{"event": "ready", "ready_s": Infinity}',
    b'{"event": "ready", "ready_s": -1.0}',
    b'{"event": "ready", "ready_s": true}',
    b'{"event": "done", "steps": 1.0, "interrupted": false}',
    b'{"event": "done", "steps": 1, "interrupted": 0}',
    b'{"event": "failed", "reason": "x", "missing": [true]}',
    b'\xff\xfe',
    b"[" * 100_000,  # deep nesting
    b'{"event": "ready", "ready_s": 1' + b"0" * 5000 + b"}",  # beyond int parsing limits
    b" " * (schema.MAX_STATUS_BYTES + 1),
])
def test_rejected(bad: bytes) -> None:
    with pytest.raises(WireError):
        decode_status(bad)


def test_forged_statuses_of_the_bad_actor_rejected() -> None:
    """launcher.badactor's status mode: none of its four is a well-formed status."""
    forged = [{"event": "fault", "kind": "crash", "ids": [0], "step": 0, "detail": {}},
              {"event": "progress"}, {"event": "done"}]
    for st_ in forged:
        with pytest.raises(WireError):
            decode_status(json.dumps(st_).encode())


@pytest.mark.parametrize(("event", "fields"), [
    ("ready", {"ready_s": float("nan")}),
    ("ready", {"ready_secs": 1.0}),
    ("progress", {}),
    ("kaput", {}),
    ("failed", {"reason": "x", "missing": {1, 2}}),  # not JSON
])
def test_encoder_refuses_what_would_not_decode(event: str, fields: dict[str, Any]) -> None:
    with pytest.raises(WireError):
        encode_status(event, **fields)


def test_fault_events_of_the_fault_runner_encode() -> None:
    """Every event a FaultRunner emits (as world.node publishes it) is a valid status."""
    from model.faultplan import (
        Arrive,
        BadActor,
        Crash,
        Drop,
        FaultPlan,
        Latency,
        Noise,
        Partition,
        Pause,
        Restart,
    )
    from world.faults import FaultRunner
    from world.world import World, WorldConfig

    plan = FaultPlan((Crash(2, "leader"), Pause(3, (1,), until=5), Restart(6, (0,)),
                      Drop(2, 0.2, until=8, src=(1, 2)), Latency(2, 2, 1, until=8),
                      Partition(3, ((0, 1), (2, 3, 4)), until=9), Noise(4, 0.1, 0.01, until=9),
                      Arrive(5, (5,)), BadActor(7, "status", 1, 3))).check(6, 20)
    world = World(WorldConfig(n_robots=6), 1, plan.late_ids())
    runner = FaultRunner(plan, world, 1)
    evs = []
    for k in range(12):
        evs += runner.begin_tick(k)
        world.apply({i: {"cmd": [0.2, 0.1], "bc": {"role": "leader" if i == 0 else "follower"}}
                     for i in runner.stepped})
    assert len({e["kind"] for e in evs}) == 14
    for ev in evs:
        ev["detail"]["signalled"] = True  # world.node adds this for process faults
        assert decode_status(encode_status("fault", **ev)) == json.loads(json.dumps(
            {"event": "fault", **ev}))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=10)
event_field = st.sampled_from([(e, f.name) for e, fs in schema.STATUS.items() for f in fs])


@given(event_field, json_values)
def test_mutated_fields_never_crash(where: tuple[str, str], value: object) -> None:
    event, name = where
    data = json.dumps({"event": event, **STATUS_EXAMPLES[event], name: value}).encode()
    try:
        st_ = decode_status(data)
    except WireError:
        return
    assert st_["event"] == event  # what got through has its event's fields
    assert set(st_) == {"event", *(f.name for f in schema.STATUS[event])}


@given(st.sampled_from(schema.STATUS_EVENTS), st.dictionaries(st.text(max_size=8),
                                                              json_values, max_size=6))
def test_random_maps_never_crash(event: str, fields: dict[str, Any]) -> None:
    try:
        decode_status(json.dumps({"event": event, **fields}).encode())
    except WireError:
        pass


@given(st.binary(max_size=600))
def test_random_bytes_never_crash(data: bytes) -> None:
    try:
        decode_status(data)
    except WireError:
        pass


@given(st.sampled_from(schema.STATUS_EVENTS), st.integers(0, 300), st.integers(1, 255))
def test_bit_flips_never_crash(event: str, pos: int, val: int) -> None:
    data = bytearray(encode_status(event, **STATUS_EXAMPLES[event]))
    data[pos % len(data)] ^= val
    try:
        decode_status(bytes(data))
    except WireError:
        pass
