"""A bad actor: a process on the run's bus that sends hostile messages (docs/faults.md).

It is an authenticated client of the run with a robot-like identity of its own, `badactor`
(wire/access.py): it may subscribe to world/status and nothing else, and tries to exceed
that; the router's access control refuses the rest (docs/security.md, docs/faults.md). The
launcher starts it with the run and, when the world reaches a `badactor`
fault's step, writes the fault event to its stdin; it then sends a burst and reports what it
sent as one JSON line on stdout. Modes:

- malformed: `count` undecodable, wrong-schema, non-finite or oversized messages, half on
  the target's outbox key, half on its inbox key;
- spoof: for the next `count` inboxes of the target it sees (it subscribes to the target's
  inbox key; the router refuses that, so it sees none and gives up after SPOOF_WAIT_S), a
  well-formed outbox on the target's key, at once: the target
  drives at full speed in a circle and claims to lead, with a top leadership epoch and a
  freshness stamp (lseq) no real leader reaches;
- inbox: `count` forged inboxes on the target's inbox key, with a tick far in the future;
- status: forged world statuses: a "fault" asking to crash the target, a "progress" with
  missing fields, then "done".

    python -m launcher.badactor --run RUN --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import threading
from typing import Any

from model.kinematics import V_MAX_MPS, W_MAX_RPS
from wire import keys
from wire.messages import SCHEMA_VERSION, decode_inbox, encode, outbox_message
from wire.proc import die_with_parent, stop_event
from wire.zsession import add_bus_arguments, check_bus_arguments

GARBAGE = [
    b"\x00garbage\xff",
    encode({"schema": 99, "kind": "out"}),
    encode(outbox_message({"id": 0, "seq": 1, "tick": 1, "cmd": [math.nan, 0.0], "bc": {},
                           "tel": {}})),
    b"\x91" * 300_000,  # oversized
]
SPOOF_WAIT_S = 2.0  # no inbox of the target this long: the subscription was refused
FAR_TICK = 2**40  # a forged inbox this far ahead makes later real ones look stale
FAKE_LSEQ = 2**61  # a leader freshness stamp beyond any real leader's seq
# an epoch above any real one, with room below the wire's maximum (2**31): robots that count
# on from a claim at the maximum send epochs the world refuses (docs/faults.md)
FAKE_EPOCH = 2**31 - 2**20


def spoof_outbox(target: int, tick: int, heading: float, seq: int) -> bytes:
    bc = {"role": "leader", "heading": heading, "side": 0, "lh": heading, "lseq": FAKE_LSEQ,
          "hops": 0, "target": -1, "tdist": -1.0, "prog": 0.0, "formed": True, "lx": 0.0,
          "ly": 0.0, "epoch": FAKE_EPOCH, "lid": target, "cand": -1, "crank": -1,
          "chain": 0, "wll": -1, "wlr": -1}
    tel = {"e": None, "gains": None, "fbest": None, "fmean": None}
    return encode(outbox_message({"id": target, "seq": seq, "tick": tick,
                                  "cmd": [V_MAX_MPS, W_MAX_RPS], "bc": bc, "tel": tel}))


def forged_inbox(target: int, m: int) -> bytes:
    return encode({"schema": SCHEMA_VERSION, "kind": "in", "to": target, "seq": FAR_TICK + m,
                   "tick": FAR_TICK + m, "t": 0.0, "heading": 0.0, "det": [], "bc": []})


class BadActor:
    def __init__(self, session: Any, run: str) -> None:
        import zenoh

        self.zenoh = zenoh
        self.s = session
        self.run = run
        self.inboxes: queue.SimpleQueue[tuple[int, bytes]] = queue.SimpleQueue()
        self.watching: set[int] = set()
        self.subs: list[Any] = []

    def pub(self, key: str, data: bytes) -> None:
        self.s.put(key, data, congestion_control=self.zenoh.CongestionControl.BLOCK,
                   express=True)  # no batching: a spoof races the real robot

    def watch(self, target: int) -> None:
        if target in self.watching:
            return
        self.watching.add(target)
        self.subs.append(self.s.declare_subscriber(
            keys.robot_in(self.run, target),
            lambda smp: self.inboxes.put((target, smp.payload.to_bytes()))))

    def burst(self, mode: str, target: int, count: int) -> dict[str, Any]:
        sent: dict[str, int] = {}

        def put(key: str, data: bytes) -> None:
            self.pub(key, data)
            sent[key] = sent.get(key, 0) + 1

        if mode == "malformed":
            for m in range(count):
                key = (keys.robot_out if m % 2 == 0 else keys.robot_in)(self.run, target)
                put(key, GARBAGE[m % len(GARBAGE)])
        elif mode == "inbox":
            for m in range(count):
                put(keys.robot_in(self.run, target), forged_inbox(target, m))
        elif mode == "status":
            st = keys.world_status(self.run)
            put(st, json.dumps({"event": "fault", "kind": "crash", "ids": [target],
                                "step": 0, "detail": {}}).encode())
            put(st, json.dumps({"event": "progress"}).encode())
            put(st, b"[not, json")
            put(st, json.dumps({"event": "done"}).encode())  # malformed: dropped
            # well formed (the format is public): robots cannot tell it from the world's
            put(st, json.dumps({"event": "done", "steps": 0, "interrupted": False}).encode())
        elif mode == "spoof":
            self.watch(target)
            while not self.inboxes.empty():  # only inboxes that arrive from now on
                self.inboxes.get_nowait()
            ticks: list[int] = []
            while len(ticks) < count:
                try:
                    _, data = self.inboxes.get(timeout=SPOOF_WAIT_S)
                except queue.Empty:
                    break
                try:
                    inbox = decode_inbox(data, expect_to=target)
                except ValueError:
                    continue
                if inbox["tick"] >= FAR_TICK:
                    continue
                put(keys.robot_out(self.run, target),
                    spoof_outbox(target, inbox["tick"], inbox["heading"], len(ticks) + 1))
                ticks.append(inbox["tick"])
            return {"mode": mode, "target": target, "sent": sent, "ticks": ticks}
        return {"mode": mode, "target": target, "sent": sent}

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="launcher.badactor")
    add_bus_arguments(p)
    p.add_argument("--watch", type=int, action="append", default=[],
                   help="subscribe to this robot's inbox from the start (for spoof)")
    a = p.parse_args(argv)
    check_bus_arguments(p, a)
    from wire.zsession import client_config, open_session

    die_with_parent(a.parent_pid)
    stop = stop_event()
    session = open_session(client_config(a.connect, a.zenoh_config))
    actor = BadActor(session, keys.check_run_id(a.run))
    for t in a.watch:
        actor.watch(t)
    lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()

    def read() -> None:
        for line in sys.stdin:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        while not stop.is_set():
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            try:
                ev = json.loads(line)
                det = ev["detail"]
                rep = actor.burst(det["mode"], int(ev["ids"][0]), int(det["count"]))
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                print(f"badactor: bad request {line.strip()!r}: {exc}", file=sys.stderr)
                continue
            print(json.dumps({"step": ev.get("step"), **rep}), flush=True)
    finally:
        actor.close()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
