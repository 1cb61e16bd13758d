"""K world shards in one process, on a dict for a bus (a fake for the pure logic of
world/sharding.py; the real processes are tests/test_shards.py's spawn runs)."""

from __future__ import annotations

from typing import Any

from launcher.engine import RobotObjects
from model.spec import RunSpec
from wire.messages import decode_inbox, decode_outbox, encode, outbox_message
from world.lockstep import TickLoop
from world.sharding import Coordinator, Shard


class LocalShards(RobotObjects):
    remote_inboxes = True

    def __init__(self, spec: RunSpec, loop: TickLoop) -> None:
        super().__init__(spec, loop.world.ids, None)
        self.coord = Coordinator(spec, loop.world)
        self.shards = [Shard(spec, s) for s in range(spec.processes.shards)]
        self.halos: dict[int, list[dict[str, Any]]] = {s: [] for s in range(len(self.shards))}

    def _answer(self, inboxes: dict[int, bytes]) -> tuple[dict[int, Any], dict[int, bytes]]:
        outs, raw = {}, {}
        for i, data in inboxes.items():
            out = self.robots[i].step(decode_inbox(data, expect_to=i, check_content=False))
            raw[i] = encode(outbox_message(out))
            outs[i] = decode_outbox(raw[i], expect_id=i)
        return outs, raw

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Any]:
        ctl = self.coord.control(tick, set(inboxes))
        reports, nxt = {}, {s: [] for s in self.halos}
        for sh in self.shards:
            halos, rep = sh.tick(tick, ctl, self.halos[sh.sid], self._answer)
            reports[sh.sid] = rep
            for t, h in halos.items():
                nxt[t].append(h)
        self.halos = nxt
        return self.coord.assemble(tick, reports, lambda b, i: decode_outbox(b, expect_id=i))


def run_sharded(spec: RunSpec) -> tuple[dict[str, Any], dict[str, Any]]:
    """(summary, shard summary) of a lockstep run with spec's shards, in one process."""
    loop = TickLoop(spec, None, "inprocess")
    ex = LocalShards(spec, loop)
    for k in range(spec.steps):
        loop.step(k, ex)
    if loop.runner.links is not None:
        loop.runner.links.counters.update(ex.coord.links_total() or {})
    return loop.summary({}), ex.coord.summary()
