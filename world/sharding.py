"""World shards: which shard owns which part of the plane, and one shard's share of a tick.

Pure (no zenoh): the shard process (world/shard.py) and the coordinator (world/node.py)
drive it; tests/test_shards.py drives K of them in one process against the one-world loop.

The rule (docs/scaling.md). The plane is a grid of square cells of side `cell_m` (default
the sensor range). Cells are ordered lexicographically, by their column then their row
(`axis` 0) or by their row then their column (`axis` 1): the primary axis is the one along
which the present robots spread furthest. That order is cut into R = K * blocks runs holding
about the same number of present robots each (a cut is a cell key: a cell is never split),
and run r belongs to shard r mod K. With blocks = 1 each shard owns one contiguous slab of
the plane. The coordinator re-cuts every `rebalance_every` ticks from the poses of that
tick (so a V bunched in a few cells is still split K ways); a new map is announced
`lead_ticks` ahead of the tick it applies from, and until then the shards send their
halos for the old and the new map both, so a shard holds every robot it will need when
the new cells become its own.

One shard's tick (`Shard`): it owns the present robots whose cell is its own; it knows them
and the halo (the robots of other shards within `reach_m` of its cells: sensor range, plus,
with latency faults, the distance robots can close while a delayed broadcast is in flight).
It builds its robots' inboxes with the one World code (same arithmetic, so the same bytes
as one world), integrates eq. (1) over the whole pose array (the same element-wise code:
only its own rows are used), and sends each other shard the robots that are within reach
of that shard's cells, with their new pose and the broadcast they sent. A robot whose new
cell is another shard's is handed over by that message: the receiver finds it in its own
cells and owns it from the next tick. Robots never know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from model.faultplan import FaultPlan, Latency
from model.kinematics import DT_S, Limits
from world import sensing
from world.faults import LinkModel
from world.lockstep import new_world
from world.world import World, WorldConfig

CPU_WARM_TICKS = 10  # a shard's CPU per tick is measured from this tick on
OFFSET = 1 << 30  # cell indices are clipped to +-(OFFSET - 1): keys fit in int64
SPAN = 1 << 31


@dataclass(frozen=True)
class ShardMap:
    """Cell -> shard for ticks from `since` on (the module's rule)."""

    shards: int
    cell_m: float
    axis: int  # 0: order by (column, row); 1: by (row, column)
    cuts: tuple[int, ...]  # R - 1 non-decreasing cell keys: run r = keys in [cuts[r-1], cuts[r])
    since: int = 0
    checker: bool = False  # no cuts: cell (a, b) belongs to shard (a + b) mod K

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(primary, secondary) integer cell indices of points (M, 2)."""
        c = np.floor(np.asarray(xy, dtype=float).reshape(-1, 2) / self.cell_m)
        c = np.clip(np.nan_to_num(c), -OFFSET + 1, OFFSET - 1).astype(np.int64)
        return (c[:, 0], c[:, 1]) if self.axis == 0 else (c[:, 1], c[:, 0])

    @staticmethod
    def key(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return (a + OFFSET) * SPAN + (b + OFFSET)

    def runs_of(self, keys: np.ndarray) -> np.ndarray:
        return np.searchsorted(np.asarray(self.cuts, dtype=np.int64), keys, side="right")

    def owner(self, xy: np.ndarray) -> np.ndarray:
        """The shard owning each point's cell."""
        if self.checker:
            a, b = self.cells(xy)
            return (a + b) % self.shards
        return self.runs_of(self.key(*self.cells(xy))) % self.shards

    def near(self, xy: np.ndarray, h: int) -> np.ndarray:
        """(M, K) bool: shard t owns a cell within h cells (in each axis) of point m's."""
        a, b = self.cells(xy)
        k = self.shards
        out = np.zeros((len(a), k), dtype=bool)
        t = np.arange(k)
        for da in range(-h, h + 1):
            if self.checker:  # cells of this column: shards (a + da + b - h .. + 2h) mod K
                lo = a + da + b - h
                hi = lo + 2 * h
            else:
                lo = self.runs_of(self.key(a + da, b - h))
                hi = self.runs_of(self.key(a + da, b + h))  # runs lo..hi meet these cells
            width = (hi - lo)[:, None]
            out |= (width + 1 >= k) | (((t[None, :] - lo[:, None]) % k) <= width)
        return out

    def to_msg(self) -> dict[str, Any]:
        return {"shards": self.shards, "cell_m": self.cell_m, "axis": self.axis,
                "cuts": list(self.cuts), "since": self.since, "checker": self.checker}

    @staticmethod
    def from_msg(d: dict[str, Any]) -> ShardMap:
        cuts = tuple(int(c) for c in d["cuts"])
        m = ShardMap(int(d["shards"]), float(d["cell_m"]), int(d["axis"]), cuts,
                     int(d["since"]), bool(d.get("checker", False)))
        if (m.shards < 1 or not m.cell_m > 0 or m.axis not in (0, 1)
                or any(x > y for x, y in zip(cuts, cuts[1:], strict=False))):
            raise ValueError("not a shard map")
        return m


REFINE_SHARE = 4  # a cell may hold at most 1/REFINE_SHARE of a run's robots...
REFINE_LIMIT = 64  # ...down to cells of cell_m / REFINE_LIMIT


def balanced_map(poses: np.ndarray, present: np.ndarray, shards: int, cell_m: float,
                 blocks: int = 1, since: int = 0) -> ShardMap:
    """The rule's cut for these poses: K * blocks runs of about equal present robots. A
    cut never splits a cell, so where robots bunch up (a V of 51 in a few 10 m cells) the
    cells are halved until none holds more than 1/REFINE_SHARE of a run's robots.
    blocks = 0: the checkerboard, cell (a, b) to shard (a + b) mod K, whatever the poses."""
    if blocks == 0:
        return ShardMap(shards, cell_m, 0, (), since, checker=True)
    xy = poses[np.asarray(present, dtype=bool), :2]
    if len(xy) == 0:
        return ShardMap(shards, cell_m, 0, (), since)
    spread = xy.max(axis=0) - xy.min(axis=0)
    axis = 0 if spread[0] >= spread[1] else 1
    r = shards * blocks
    cap = max(1, len(xy) // (r * REFINE_SHARE))
    cell = cell_m
    while True:
        probe = ShardMap(shards, cell, axis, (), since)
        keys = np.sort(probe.key(*probe.cells(xy)))
        _, counts = np.unique(keys, return_counts=True)
        if counts.max() <= cap or cell <= cell_m / REFINE_LIMIT:
            break
        cell /= 2.0
    cuts = tuple(int(keys[(i * len(keys)) // r]) for i in range(1, r))
    return ShardMap(shards, cell, axis, cuts, since)


def max_delay_of(plan: FaultPlan) -> int:
    """Most extra ticks a broadcast can be held back (latency faults), as LinkModel."""
    return int(sum(f.ticks + f.jitter for f in plan.faults if isinstance(f, Latency)))


def lead_ticks(plan: FaultPlan) -> int:
    """Ticks between announcing a new map and using it: a shard must have heard the
    broadcasts a delayed message may still deliver before its new cells are its own."""
    return max_delay_of(plan) + 2


def reach_m(plan: FaultPlan, range_m: float, limits: Limits | None = None) -> float:
    """How far from its cells a shard needs the other shards' robots: the sensor range;
    with latency, plus how far two robots close in while a broadcast is delayed (each moves
    at most v_max a tick) over the lead of a map change."""
    d = max_delay_of(plan)
    if d == 0:
        return range_m
    v = (limits or Limits()).v_max_mps
    return range_m + 3.0 * v * DT_S * (lead_ticks(plan) + d + 1)


def halo_cells(cell_m: float, reach: float) -> int:
    return max(1, math.ceil(reach / cell_m))


class ShardWorld(World):
    """A World that senses only the robots this shard knows (its own and its halo)."""

    def __init__(self, cfg: WorldConfig, seed: int, absent: tuple[int, ...] = ()) -> None:
        super().__init__(cfg, seed, absent)
        self.known = np.ones(cfg.n_robots, dtype=bool)

    def detections(self) -> list[list[sensing.Detection]]:
        return sensing.detections(self.poses, self.ids, self.cfg.sensor, self.rng,
                                  self.present & self.known)


@dataclass
class ShardStats:
    owned: list[int] = field(default_factory=list)  # per tick: robots owned
    halo: list[int] = field(default_factory=list)  # per tick: other shards' robots known
    sent_rows: int = 0  # halo rows sent to other shards
    handed_in: int = 0  # robots this shard took over from another


class Shard:
    """Shard `sid` of K: its World replica, the robots it owns, its halo (module doc)."""

    def __init__(self, spec: Any, sid: int) -> None:
        self.spec, self.sid = spec, sid
        self.k = spec.processes.shards
        plan = spec.faults
        self.world = new_world(spec, ShardWorld)
        self.links: LinkModel | None = None
        if plan.has("drop", "latency", "partition"):
            self.links = LinkModel(plan, spec.n, spec.seed)
            self.world.install_links(self.links)
        self.reach = reach_m(plan, self.world.cfg.sensor.range_m)
        self.maps: list[ShardMap] = []
        self.owned: set[int] = set()
        self.handing: list[int] = []  # owned now, another shard's next tick (by motion/map)
        self.at = 0  # the tick being worked
        self.stats = ShardStats()

    # -- the maps ----------------------------------------------------------------------------
    def add_map(self, m: ShardMap) -> None:
        if self.maps and m.since < self.maps[-1].since:
            raise ValueError("shard maps must come in order")
        self.maps.append(m)

    def map_at(self, k: int) -> ShardMap:
        cur = [m for m in self.maps if m.since <= k]
        if not cur:
            raise ValueError(f"no shard map for tick {k}")
        return cur[-1]

    def maps_from(self, k: int) -> list[ShardMap]:
        """The map of tick k and every one announced after it."""
        cur = self.map_at(k)
        return [cur, *(m for m in self.maps if m.since > k)]

    # -- a tick ------------------------------------------------------------------------------
    def begin(self, k: int, ctl: dict[str, Any], halos: list[dict[str, Any]]) -> list[int]:
        """Tick k's state from the coordinator's control message and the other shards'
        halos (sent at the end of k - 1); returns the robots this shard owns at k."""
        w = self.world
        if k != w.tick:
            raise ValueError(f"shard at tick {w.tick} got tick {k}")
        if ctl.get("map") is not None:
            self.add_map(ShardMap.from_msg(ctl["map"]))
        self.maps = [m for m in self.maps if m.since >= self.map_at(k).since]
        if ctl.get("absent") is not None:
            w.present[:] = True
            w.present[list(ctl["absent"])] = False
        placed = [int(i) for i in ctl.get("place", {})]
        for i, p in ctl.get("place", {}).items():
            w.poses[int(i)] = p
        if k == 0:
            known = np.ones(w.cfg.n_robots, dtype=bool)
            cand = np.arange(w.cfg.n_robots)
        else:
            known = np.zeros(w.cfg.n_robots, dtype=bool)
            halo_ids = []
            for h in halos:
                ids = h["ids"]
                if ids:
                    w.poses[ids] = h["poses"]
                halo_ids += ids
                for j, bc in zip(ids, h["bc"], strict=True):
                    if bc is None:
                        w.broadcasts.pop(j, None)
                    else:
                        w.broadcasts[j] = bc
                        if self.links is not None:
                            w.sent.setdefault(k - 1, {})[j] = bc
            known[halo_ids] = True
            known[list(self.owned)] = True
            known[placed] = True
            cand = np.flatnonzero(known)
        cand = cand[w.present[cand]]
        mine = cand[self.map_at(k).owner(w.poses[cand, :2]) == self.sid]
        new = set(mine.tolist())
        if k > 0:
            self.stats.handed_in += len(new - self.owned - set(placed))
        self.owned = new
        known &= w.present
        w.known = known
        self.stats.owned.append(len(new))
        self.stats.halo.append(int(known.sum()) - len(new))
        self.at = k
        return sorted(new)

    def inboxes(self, off: set[int]) -> dict[int, bytes]:
        """The inboxes of the robots it owns that run this tick (not in `off`)."""
        return self.world.inbox_bytes(sorted(self.owned - off))

    def tick(self, k: int, ctl: dict[str, Any], halos: list[dict[str, Any]],
             answer: Any) -> tuple[dict[int, dict[str, Any]], dict[str, Any]]:
        """The whole of tick k at this shard: `answer(inboxes)` delivers its robots'
        inboxes and returns ({id: outbox}, {id: outbox bytes}); returns the halos for the
        other shards and the report for the coordinator."""
        owned = self.begin(k, ctl, halos)
        poses = self.world.poses[owned].tolist()
        inboxes = self.inboxes({int(i) for i in ctl.get("off", ())})
        heard = [self.world.inbox_ids[i] for i in inboxes]
        outs, raw = answer(inboxes)
        out_ids = sorted(outs)
        report = {"tick": k, "from": self.sid, "ids": owned, "poses": poses,
                  "out_ids": out_ids, "outs": [raw[i] for i in out_ids],
                  "in_ids": list(inboxes), "heard": heard, "halo": self.stats.halo[-1],
                  "handed_in": self.stats.handed_in}
        halos_out = self.end(outs)
        report["sent_rows"] = self.stats.sent_rows
        report["links"] = None if self.links is None else dict(self.links.counters)
        return halos_out, report

    def end(self, outs: dict[int, dict[str, Any]]) -> dict[int, dict[str, Any]]:
        """Integrate tick k; return the halo for each other shard: its robots within reach
        of that shard's cells (for tick k + 1 and any map announced), pose and broadcast."""
        w = self.world
        k = w.tick
        w.apply(outs)
        ids = np.array(sorted(self.owned), dtype=np.int64)
        # robots that will be another shard's at k + 1 (the receiver finds them in its halo)
        nxt = self.map_at(k + 1).owner(w.poses[ids, :2]) if len(ids) else ids
        self.handing = ids[nxt != self.sid].tolist()
        halos: dict[int, dict[str, Any]] = {}
        near = np.zeros((len(ids), self.k), dtype=bool)
        if len(ids):
            for m in self.maps_from(k + 1):
                near |= m.near(w.poses[ids, :2], halo_cells(m.cell_m, self.reach))
        for t in range(self.k):
            if t == self.sid:
                continue
            sel = ids[near[:, t]] if len(ids) else ids
            rows = sel.tolist()
            self.stats.sent_rows += len(rows)
            halos[t] = {"tick": k + 1, "from": self.sid, "ids": rows,
                        "poses": w.poses[sel].tolist() if rows else [],
                        "bc": [outs[i]["bc"] if i in outs else None for i in rows]}
        return halos


def owners_at(maps: list[ShardMap], k: int, poses: np.ndarray,
              present: np.ndarray) -> np.ndarray:
    """The shard owning each robot at tick k (-1: no body)."""
    m = [x for x in maps if x.since <= k][-1]
    own = m.owner(poses[:, :2])
    return np.where(present, own, -1)


class Planner:
    """The coordinator's side of the rule: the maps, when to re-cut, and the crossings."""

    def __init__(self, spec: Any) -> None:
        p = spec.processes
        self.k, self.cell_m, self.every, self.blocks = (p.shards, p.shard_cell_m,
                                                        p.rebalance_every, p.shard_blocks)
        self.lead = lead_ticks(spec.faults)
        self.maps: list[ShardMap] = []
        self.last_owner: np.ndarray | None = None
        self.crossings = 0  # a robot's cell moved to another shard's (same map)
        self.rebalanced = 0  # a robot's cell changed shard with a new map
        self.by_robot = np.zeros(spec.n, dtype=np.int64)
        self.rebalances = 0

    def announce(self, k: int, poses: np.ndarray, present: np.ndarray) -> ShardMap | None:
        """The map to send with tick k's control message, if any."""
        if k == 0:
            m = balanced_map(poses, present, self.k, self.cell_m, self.blocks, 0)
        elif self.every and k % self.every == 0 and self.blocks > 0:
            m = balanced_map(poses, present, self.k, self.cell_m, self.blocks, k + self.lead)
            last = self.maps[-1]
            if (m.axis, m.cuts) == (last.axis, last.cuts):
                return None
            self.rebalances += 1
        else:
            return None
        self.maps.append(m)
        return m

    def observe(self, k: int, poses: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Owners at tick k; counts the handovers since k - 1 by their cause: a robot that
        moved into another shard's cell (a crossing), or whose cell a new map gave to
        another shard (rebalanced)."""
        applies = [x for x in self.maps if x.since <= k]
        own = owners_at(applies, k, poses, present)
        prev = self.last_owner
        if prev is not None:
            moved = (own != prev) & (own >= 0) & (prev >= 0)
            if len(applies) >= 2 and applies[-1].since == k:
                old = owners_at(applies[:-1], k, poses, present)
                by_map = moved & (old == prev)  # under the old map it would have stayed
                self.rebalanced += int(by_map.sum())
                self.crossings += int((moved & ~by_map).sum())
            else:
                self.crossings += int(moved.sum())
            self.by_robot += moved
        self.last_owner = own
        return own

    def summary(self) -> dict[str, Any]:
        changed = self.by_robot[self.by_robot > 0]
        return {"crossings": self.crossings, "rebalanced": self.rebalanced,
                "rebalances": self.rebalances, "robots_handed_over": int(changed.size),
                "handovers_per_robot_min": int(self.by_robot.min()) if self.by_robot.size
                else 0, "maps_announced": len(self.maps)}


class Coordinator:
    """The one world's side of a sharded tick (pure): tick k's control message for the
    shards, and the shards' reports put back together as one world's outboxes."""

    def __init__(self, spec: Any, world: World) -> None:
        self.spec, self.world, self.k = spec, world, spec.processes.shards
        self.planner = Planner(spec)
        self.present = world.present.copy()
        self.owner = np.full(spec.n, -1, dtype=np.int64)
        self.checks = {"ownership_mismatch": 0, "pose_mismatch": 0}
        self.per_shard: dict[int, dict[str, Any]] = {}
        self.links_base: dict[str, int] | None = None

    def control(self, k: int, served: set[int]) -> dict[str, Any]:
        w = self.world
        msg: dict[str, Any] = {"tick": k, "off": sorted(set(w.ids) - served)}
        if k == 0 or not np.array_equal(w.present, self.present):
            msg["absent"] = np.flatnonzero(~w.present).tolist()
        arrived = np.flatnonzero(w.present & ~self.present).tolist()
        if arrived:
            msg["place"] = {str(i): w.poses[i].tolist() for i in arrived}
        self.present = w.present.copy()
        m = self.planner.announce(k, w.poses, w.present)
        if m is not None:
            msg["map"] = m.to_msg()
        self.owner = self.planner.observe(k, w.poses, w.present)
        return msg

    def assemble(self, k: int, reports: dict[int, dict[str, Any]],
                 decode: Any) -> dict[int, dict[str, Any]]:
        """Tick k's outboxes from the K reports; `decode(bytes, id)` checks each outbox.
        Counts robots reported by a shard that does not own them by the coordinator's map,
        and robots whose pose at a shard differs from the one world's (both should be 0)."""
        w = self.world
        outs: dict[int, dict[str, Any]] = {}
        seen = np.zeros(self.spec.n, dtype=bool)
        w.inbox_ids = [[] for _ in w.ids]
        for s, rep in sorted(reports.items()):
            ids = rep["ids"]
            if ids:
                seen[ids] = True
                self.checks["ownership_mismatch"] += int((self.owner[ids] != s).sum())
                diff = np.asarray(rep["poses"], dtype=float) != w.poses[ids]
                self.checks["pose_mismatch"] += int(diff.any(axis=1).sum())
            for i, data in zip(rep["out_ids"], rep["outs"], strict=True):
                outs[i] = decode(data, i)
            for i, heard in zip(rep["in_ids"], rep["heard"], strict=True):
                w.inbox_ids[i] = heard
            st = self.per_shard.setdefault(s, {"owned": [], "halo": []})
            if k < CPU_WARM_TICKS:
                st.pop("cpu", None)
            st["owned"].append(len(ids))
            st["halo"].append(rep["halo"])
            st.update({key: rep.get(key) for key in ("sent_rows", "handed_in", "counters",
                                                      "links", "halo_bytes")})
            if rep.get("cpu_s") is not None:  # process CPU, from tick CPU_WARM_TICKS on
                st.setdefault("cpu", []).append((k, float(rep["cpu_s"])))
                st["cpu"] = [st["cpu"][0], st["cpu"][-1]]
        self.checks["ownership_mismatch"] += int(((self.owner >= 0) & ~seen).sum())
        return dict(sorted(outs.items()))

    def links_total(self) -> dict[str, int] | None:
        got = [st["links"] for st in self.per_shard.values() if st.get("links")]
        if not got:
            return None
        return {key: sum(int(g.get(key, 0)) for g in got) for key in got[0]}

    def counters_total(self) -> dict[str, Any]:
        tot: dict[str, Any] = {}
        for st in self.per_shard.values():
            for key, v in (st.get("counters") or {}).items():
                if isinstance(v, dict):
                    d = tot.setdefault(key, {})
                    for r, n in v.items():
                        d[r] = d.get(r, 0) + n
                else:
                    tot[key] = tot.get(key, 0) + v
        return tot

    def summary(self) -> dict[str, Any]:
        p = self.spec.processes
        per = []
        for s in range(self.k):
            st = self.per_shard.get(s, {"owned": [], "halo": []})
            o, h = st["owned"] or [0], st["halo"] or [0]
            cpu = st.get("cpu") or []
            ms = None
            if len(cpu) == 2 and cpu[1][0] > cpu[0][0]:
                ms = 1000.0 * (cpu[1][1] - cpu[0][1]) / (cpu[1][0] - cpu[0][0])
            per.append({"shard": s, "owned_mean": float(np.mean(o)), "owned_max": int(max(o)),
                        "halo_mean": float(np.mean(h)), "halo_max": int(max(h)),
                        "halo_rows_sent": st.get("sent_rows", 0),
                        "halo_bytes_sent": st.get("halo_bytes") or 0,
                        "handed_in": st.get("handed_in", 0), "cpu_ms_per_tick": ms})
        return {"shards": self.k, "cell_m": p.shard_cell_m,
                "rebalance_every": p.rebalance_every, "blocks": p.shard_blocks,
                **self.planner.summary(), **self.checks, "per_shard": per}
