"""The messages between the world (coordinator) and its shards (docs/scaling.md).

    ctl     world -> shards, tick k: robots not served (`off`), bodies not in the world
            (`absent`, when it changed), arrivals' poses (`place`), a new shard map (`map`)
    halo    shard s -> shard t, for tick k + 1: ids, poses, and each one's broadcast of k
    report  shard s -> world, tick k: the robots it owns and their poses at k, its robots'
            outboxes (the robots' own bytes), whom each inbox carried, its counters

msgpack maps like the tick's messages (wire/messages.py). They come only from the run's own
processes (the ACL lets nobody else put on these keys), so decoding checks the shape and
the kind, not every bound; the outboxes inside a report are checked again by the world
with `decode_outbox`.
"""

from __future__ import annotations

from typing import Any

from wire.messages import SCHEMA_VERSION, WireError, _unpack, encode

MAX_SHARD_BYTES = 1 << 20  # the sessions' receive limit (wire/zsession.py): a report carries
# ~0.3-0.4 KB per robot owned, so a shard may own up to ~2500 robots
FIELDS = {
    "ctl": {"tick", "off"},
    "halo": {"tick", "from", "ids", "poses", "bc"},
    "report": {"tick", "from", "ids", "poses", "out_ids", "outs", "in_ids", "heard", "halo",
               "handed_in", "sent_rows", "links", "counters"},
}


def encode_shard(kind: str, msg: dict[str, Any]) -> bytes:
    return encode({"schema": SCHEMA_VERSION, "kind": kind, **msg})


def decode_shard(data: bytes, kind: str) -> dict[str, Any]:
    """A shard message of `kind`; WireError if it is not one."""
    msg = _unpack(data, MAX_SHARD_BYTES, max_bin_len=MAX_SHARD_BYTES)
    if msg.get("kind") != kind or not FIELDS[kind] <= set(msg):
        raise WireError(f"not a shard {kind}")
    if type(msg["tick"]) is not int or msg["tick"] < 0:
        raise WireError(f"shard {kind}: bad tick")
    if kind != "ctl":
        n = len(msg["ids"])
        if type(msg["from"]) is not int or len(msg["poses"]) != n:
            raise WireError(f"shard {kind}: fields do not agree")
        if kind == "halo" and len(msg["bc"]) != n:
            raise WireError("shard halo: fields do not agree")
    return msg
