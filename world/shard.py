"""A world shard process: one region of the plane behind a Zenoh session (docs/scaling.md).

Each tick k it waits for the world's control message and the other shards' halos, then
runs its share of the tick (world/sharding.py `Shard.tick`): it publishes the inboxes of
the robots it owns, collects their outboxes under the lockstep rules (the `Mailbox` of
world/lockstep.py, as the one world does), integrates, sends each other shard its halo
and the world its report. It listens on the outbox key of exactly the robots it owns
(subscriptions follow handovers) and keeps one publisher per robot it has served.

It ends when the world says "done" or "failed", when the world's liveliness token goes,
on SIGTERM, or when the run's last tick is done. A tick whose control message or halos do
not come within `--wait-timeout` seconds ends it with exit code 3 (the world, which waits
for its report, then ends the run: a shard is not replaced).

    python -m world.shard --spec DIR/spec.json --run RUN --shard S --connect tcp/...
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import asdict
from typing import Any, cast

from wire import keys
from wire.messages import WireError, encode_outbox
from wire.proc import die_with_parent, stop_event
from wire.shardmsg import decode_shard, encode_shard
from wire.status import decode_status
from wire.zsession import add_bus_arguments, add_spec_argument, check_bus_arguments, load_spec
from world.lockstep import Counters, Liveness, Mailbox
from world.sharding import Shard

LOCKSTEP_DEADLINE_S = 5.0  # as the one world: a live robot silent this long is skipped
END_WAIT_S = 30.0  # after the last tick: wait this long for the world's "done"
WORLD_GONE_S = 10.0  # the world's token gone this long (not back): the run is over


class Inbound:
    """Control messages and halos by tick, filled by the session's threads."""

    def __init__(self, k: int, sid: int) -> None:
        self.k, self.sid = k, sid
        self.cond = threading.Condition()
        self.ctl: dict[int, dict[str, Any]] = {}
        self.halos: dict[int, dict[int, dict[str, Any]]] = {}
        self.bad = 0
        self.world_gone = False  # the world said done or failed, or its token is long gone
        self.token_lost: float | None = None

    def on_ctl(self, data: bytes) -> None:
        try:
            msg = decode_shard(data, "ctl")
        except WireError:
            with self.cond:
                self.bad += 1
            return
        with self.cond:
            self.ctl[msg["tick"]] = msg
            self.cond.notify_all()

    def on_halo(self, key: str, data: bytes) -> None:
        try:
            msg = decode_shard(data, "halo")
            if keys.shard_id_of(key) != self.sid or not 0 <= msg["from"] < self.k \
                    or not key.endswith(f"/from/{msg['from']}"):
                raise WireError("halo on a foreign key")
        except WireError:
            with self.cond:
                self.bad += 1
            return
        with self.cond:
            self.halos.setdefault(msg["tick"], {})[msg["from"]] = msg
            self.cond.notify_all()

    def gone(self) -> None:
        with self.cond:
            self.world_gone = True
            self.cond.notify_all()

    def world_token(self, up: bool) -> None:
        with self.cond:
            self.token_lost = None if up else time.monotonic()

    def wait(self, k: int, stop: Any, timeout: float) -> tuple[dict[str, Any],
                                                               list[dict[str, Any]]] | None:
        """Tick k's control message and the K - 1 halos for it; None: stopped or late."""
        need = 0 if k == 0 else self.k - 1
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                got = self.halos.get(k, {})
                if k in self.ctl and len(got) >= need:
                    self.halos.pop(k, None)
                    return self.ctl.pop(k), [got[s] for s in sorted(got)]
                now = time.monotonic()
                left = deadline - now
                if self.token_lost is not None and now - self.token_lost > WORLD_GONE_S:
                    self.world_gone = True
                if left <= 0 or stop.is_set() or self.world_gone:
                    return None
                self.cond.wait(timeout=min(left, 0.05))


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="world.shard")
    add_bus_arguments(p)
    add_spec_argument(p)
    p.add_argument("--shard", type=int, required=True)
    p.add_argument("--wait-timeout", type=float, default=120.0,
                   help="seconds to wait for a tick's control message and halos")
    p.add_argument("--start-timeout", type=float, default=1260.0,
                   help="seconds to wait for tick 0's (the world waits for every robot first)")
    a = p.parse_args(argv)
    check_bus_arguments(p, a)
    a.spec_obj = load_spec(p, a.spec)
    keys.check_run_id(a.run)
    if not 0 <= a.shard < a.spec_obj.processes.shards:
        p.error(f"--shard must be in [0, {a.spec_obj.processes.shards - 1}], got {a.shard}")
    return a


def run(a: argparse.Namespace) -> int:
    import zenoh

    from wire.zsession import client_config, open_session

    die_with_parent(a.parent_pid)
    stop = stop_event()
    spec, sid, run_id = a.spec_obj, a.shard, a.run
    shard = Shard(spec, sid)
    counters = Counters()
    mail = Mailbox(counters, spec.n, run_id)
    live = Liveness(spec.n)
    inbound = Inbound(spec.processes.shards, sid)
    session = open_session(client_config(a.connect, a.zenoh_config))
    block = zenoh.CongestionControl.BLOCK

    def on_status(s: Any) -> None:
        try:
            if decode_status(s.payload.to_bytes())["event"] in ("done", "failed"):
                inbound.gone()
        except WireError:
            pass

    def on_world_token(s: Any) -> None:
        inbound.world_token(s.kind == zenoh.SampleKind.PUT)

    def on_outbox(s: Any) -> None:
        line = mail.on_sample(str(s.key_expr), s.payload.to_bytes())
        if line is not None:
            print(f"shard {sid}: {line}", file=sys.stderr)

    subs: list[Any] = [
        session.declare_subscriber(keys.shard_ctl(run_id), lambda s: inbound.on_ctl(
            s.payload.to_bytes())),
        session.declare_subscriber(keys.shard_halos_to(run_id, sid), lambda s: inbound.on_halo(
            str(s.key_expr), s.payload.to_bytes())),
        session.declare_subscriber(keys.world_status(run_id), on_status),
        session.liveliness().declare_subscriber(
            keys.all_alive_robots(run_id), lambda s: live.on_sample(
                str(s.key_expr), s.kind == zenoh.SampleKind.PUT, shard.at), history=True),
        session.liveliness().declare_subscriber(keys.alive_world(run_id), on_world_token),
    ]
    out_subs: dict[int, Any] = {}  # robot id -> subscriber of its outbox
    pubs: dict[int, Any] = {}
    halo_pubs = {t: session.declare_publisher(keys.shard_halo(run_id, t, sid),
                                              congestion_control=block)
                 for t in range(spec.processes.shards) if t != sid}
    report_pub = session.declare_publisher(keys.shard_report(run_id, sid),
                                           congestion_control=block)

    def follow(owned: list[int]) -> None:
        """Listen to the outboxes of exactly the robots owned now (handovers)."""
        want = set(owned)
        for i in sorted(set(out_subs) - want):
            out_subs.pop(i).undeclare()
        for i in sorted(want - set(out_subs)):
            out_subs[i] = session.declare_subscriber(keys.robot_out(run_id, i), on_outbox)

    def answer(inboxes: dict[int, bytes]) -> tuple[dict[int, Any], dict[int, bytes]]:
        k = shard.at
        follow(sorted(shard.owned))
        mail.open(k)
        for i, data in inboxes.items():
            if i not in pubs:
                pubs[i] = session.declare_publisher(keys.robot_in(run_id, i),
                                                    congestion_control=block)
            pubs[i].put(data)
            counters.sent += 1
        want = set(inboxes)
        mail.wait_all(k, want, live, time.monotonic() + LOCKSTEP_DEADLINE_S)
        outs = mail.take(k, realtime=False, alive=want & live())
        counters.tally(k, want, outs)
        return outs, {i: encode_outbox(cast(Any, o)) for i, o in outs.items()}

    token = session.liveliness().declare_token(keys.alive_shard(run_id, sid))
    code = 0
    halo_bytes = 0
    try:
        for k in range(spec.steps):
            limit = a.start_timeout if k == 0 else a.wait_timeout
            got = inbound.wait(k, stop, limit)
            if got is None:
                if not (stop.is_set() or inbound.world_gone):
                    print(f"shard {sid}: no control message or halos for tick {k} in "
                          f"{limit} s", file=sys.stderr)
                    code = 3
                break
            ctl, halos = got
            halos_out, report = shard.tick(k, ctl, halos, answer)
            for i in shard.handing:  # before the new owner can serve them (it needs our halo)
                sub = out_subs.pop(i, None)
                if sub is not None:
                    sub.undeclare()
            for t, h in halos_out.items():
                data = encode_shard("halo", h)
                halo_bytes += len(data)
                halo_pubs[t].put(data)
            report["halo_bytes"] = halo_bytes
            report["cpu_s"] = time.process_time()  # the whole process: Zenoh's threads too
            with mail.cond:
                c = asdict(counters)
            c["invalid"] += inbound.bad
            report["counters"] = c
            report_pub.put(encode_shard("report", report))
        else:  # the last tick: stay on the bus until the world has everything
            inbound.wait(spec.steps, stop, END_WAIT_S)
    finally:
        for obj in (token, *subs, *out_subs.values(), *pubs.values(), *halo_pubs.values(),
                    report_pub):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001
                pass
        session.close()
    return code


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


if __name__ == "__main__":
    raise SystemExit(main())
