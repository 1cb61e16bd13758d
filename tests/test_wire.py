"""Wire format: round trips, and hostile bytes are rejected with WireError only."""

import math

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wire.messages import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    WireError,
    decode_inbox,
    decode_outbox,
    encode,
    inbox_message,
    outbox_message,
)


def bcast(**over):  # type: ignore[no-untyped-def]
    bc = {"role": "follower", "heading": 0.5, "side": 1, "lh": 1.2, "lseq": 10, "hops": 2,
          "target": 3, "tdist": 1.1, "prog": 2.0, "formed": True, "lx": 1.0, "ly": -2.0,
          "epoch": 0, "lid": 0, "cand": -1, "crank": -1,
          "chain": 0, "wll": -1, "wlr": -1}
    bc.update(over)
    return bc


def outbox(**over):  # type: ignore[no-untyped-def]
    out = {"id": 4, "seq": 7, "tick": 6, "cmd": [0.2, -0.1], "bc": bcast(),
           "tel": {"e": [0.1, 0.0, 0.0], "gains": [0.0] * 9, "fbest": 0.1, "fmean": 0.2}}
    out.update(over)
    return outbox_message(out)


def inbox() -> dict:  # type: ignore[type-arg]
    return inbox_message(4, 6, 6, 0.6, 0.3, [[1, 2.0, 0.5]], [[1, bcast()]])


def test_preencoded_inbox_equals_plain_encoding() -> None:
    from wire.messages import encode_inbox

    bcs = {j: bcast(target=j) for j in range(20)}
    det = [[j, 1.0 + j, 0.1] for j in range(20)]
    plain = inbox_message(4, 6, 6, 0.6, 0.3, det, [[j, bcs[j]] for j in range(20)])
    fast = encode_inbox(4, 6, 6, 0.6, 0.3, det, list(range(20)),
                        {j: encode(b) for j, b in bcs.items()})
    assert decode_inbox(fast) == decode_inbox(encode(plain))
    assert fast == encode(plain)


def test_round_trips_are_identity() -> None:
    msg = outbox()
    dec = decode_outbox(encode(msg), expect_id=4)
    assert {"schema": SCHEMA_VERSION, "kind": "out", **dec} == msg
    dec_in = decode_inbox(encode(inbox()), expect_to=4)
    assert {"schema": SCHEMA_VERSION, "kind": "in", **dec_in} == inbox()
    assert decode_inbox(encode(inbox()), check_content=False) == dec_in


@pytest.mark.parametrize("bad", [
    b"\xc1garbage",
    encode({**outbox(), "schema": SCHEMA_VERSION + 1}),
    encode(outbox(cmd=[math.nan, 0.0])),
    encode(outbox(cmd=[math.inf, 0.0])),
    encode(outbox(cmd=[True, 0.0])),
    encode(outbox(bc=bcast(side=2))),
    encode(outbox(bc=bcast(role="king"))),
    encode(outbox(bc=bcast(heading="north"))),
    encode(outbox(bc={**bcast(), "extra": 1})),
    encode(outbox(id=-1)),
    encode([1, 2, 3]),
    b"\x92" * 5000,  # deep nesting
])
def test_rejected(bad: bytes) -> None:
    with pytest.raises(WireError):
        decode_outbox(bad)


def test_other_robots_id_rejected() -> None:
    with pytest.raises(WireError, match="key of robot 5"):
        decode_outbox(encode(outbox()), expect_id=5)


def test_oversized_rejected_before_parsing() -> None:
    with pytest.raises(WireError, match="exceeds"):
        decode_outbox(b"\x00" * (MAX_MESSAGE_BYTES + 1))


def test_integer_map_keys_rejected() -> None:
    msg = {**outbox(), 1: 2}  # a valid outbox plus one integer key
    with pytest.raises(WireError, match="not msgpack"):
        decode_outbox(msgpack.packb(msg))


@pytest.mark.parametrize("over", [
    {"lh": 0.5, "lx": None},  # relayed leader info must come whole (a robot indexes it)
    {"lh": None, "lseq": 5, "lx": None, "ly": None},
    {"lh": 0.5, "lseq": -1},
    {"lid": -1},  # a relayed heading names its leader
    {"lh": None, "lseq": -1, "lx": None, "ly": None},  # ... and no heading, no leader
    {"cand": 3},  # a candidate comes with its rank
    {"crank": 1},
])
def test_inconsistent_relay_rejected(over: dict) -> None:  # type: ignore[type-arg]
    with pytest.raises(WireError):
        decode_outbox(encode(outbox(bc=bcast(**over))))


msgpack_ints = st.integers(-(2**63), 2**64 - 1)  # what msgpack can carry at all
field_values = st.one_of(st.none(), st.booleans(), msgpack_ints,
                         st.floats(allow_nan=True), st.text(max_size=5),
                         st.lists(msgpack_ints, max_size=3))


@given(st.sampled_from(["id", "seq", "tick", "cmd", "bc", "tel"]), field_values)
def test_mutated_outbox_fields_never_crash(name: str, value: object) -> None:
    try:
        decode_outbox(encode(outbox(**{name: value})))
    except WireError:
        pass


@given(st.sampled_from(sorted(bcast())), field_values)
def test_mutated_broadcast_fields_never_crash(name: str, value: object) -> None:
    try:
        out = decode_outbox(encode(outbox(bc=bcast(**{name: value}))))
    except WireError:
        return
    bc = out["bc"]  # what got through is usable by a robot
    assert isinstance(bc["heading"], float) and bc["side"] in (-1, 0, 1)


@given(st.binary(max_size=600))
def test_random_bytes_never_crash(data: bytes) -> None:
    for dec in (decode_outbox, decode_inbox):
        try:
            dec(data)
        except WireError:
            pass


@given(st.integers(0, 300), st.integers(0, 255))
def test_bit_flips_never_crash(pos: int, val: int) -> None:
    data = bytearray(encode(outbox()))
    data[pos % len(data)] ^= val
    try:
        decode_outbox(bytes(data))
    except WireError:
        pass


def _check_outcome(check, bc):  # type: ignore[no-untyped-def]
    """(result dict or None, error message or None) of one checker on a copy of bc."""
    try:
        return check(dict(bc)), None
    except WireError as exc:
        return None, str(exc)


@given(st.dictionaries(st.sampled_from(sorted(bcast())), field_values, max_size=4),
       st.booleans())
def test_generated_broadcast_check_equals_the_loop(over: dict, drop: bool) -> None:  # type: ignore[type-arg]
    """The straight-line checker generated from the table accepts, converts and refuses
    (with the same message) exactly what the reference loop over the table does."""
    from wire.messages import check_broadcast, check_broadcast_loop

    bc = bcast(**over)
    if drop and over:
        del bc[next(iter(over))]
    assert _check_outcome(check_broadcast, bc) == _check_outcome(check_broadcast_loop, bc)


def test_lean_runtime_sets_one_thread_unless_told_otherwise(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """A robot's Zenoh runtimes go onto one thread, but a ZENOH_RUNTIME the user set wins."""
    import os

    from wire.zsession import ONE_THREAD_RUNTIME, lean_runtime

    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    lean_runtime()
    assert os.environ["ZENOH_RUNTIME"] == ONE_THREAD_RUNTIME
    for rt in ("rx", "tx", "net", "acc"):
        assert f"{rt}: (handover: app)" in ONE_THREAD_RUNTIME
    monkeypatch.setenv("ZENOH_RUNTIME", "(rx: (worker_threads: 2))")
    lean_runtime()
    assert os.environ["ZENOH_RUNTIME"] == "(rx: (worker_threads: 2))"
