"""Who leads: leadership claims, their liveness, and the election when the leader is lost.

Pure logic over what reaches one robot (docs/faults.md has the rule and why it converges).

A *claim* is (epoch, leader id). A leader stamps its claim with its own sequence number
(`lseq`) every tick, and followers relay the freshest stamp of the claim they follow. A claim
is *live* at a robot while its stamp keeps growing there: a stamp that has not grown for
`timeout_ticks` is a lost leader (only a running leader makes stamps grow, so a dead
leader's claim dies everywhere within one timeout of its last relayed stamp).

Among live claims the newer epoch wins, then the lower leader id: every robot adopts the
best live claim it hears, and a leader that hears a better live claim steps down. The best
live claim of a connected group floods it hop by hop, so the group ends with one leader.

With no live claim, a robot that had one (or that has heard none for `grace_ticks`) starts
an election for epoch = (highest epoch it knows) + 1. It supports a candidate: itself at
first, with a rank set by the robot (`candidate_rank`: robots in formation first, then the
one farthest forward along the lost leader's heading), so the V re-forms around a robot
already at its front and the wings behind it need not move. Each tick it takes the
best candidate of itself and its neighbours in election, by (higher election epoch, lower
rank, lower id). A candidate that has supported itself for `settle_ticks` with nobody
better in sight becomes leader of the election epoch. An election that has produced no live
claim after `retry_ticks` (its candidate died, say) starts again one epoch higher. A robot
that senses nobody at all starts no election for `lone_ticks`; one that was not in
formation when the leader was lost starts none at all (it joins one a formed robot
started): it is likely a straggler cut off while joining and heading back (agents.robot),
not a part that needs its own leader.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from agents.formation import Seen

NO_RANK = 4096  # ranks are below this (the wire's bound on `crank`)
TIMEOUT_TICKS = 12  # a leader stamp not growing for 1.2 s: the leader is lost
SETTLE_TICKS = 8  # a candidate unchallenged for 0.8 s takes the lead
GRACE_TICKS = 50  # a robot that never heard a leader waits 5 s before it stands itself
RETRY_TICKS = 40  # an election with no leader after 4 s starts over one epoch higher
LONE_TICKS = 300  # a robot that senses nobody at all waits 30 s before it leads itself
MAX_EPOCH = 2**31  # the wire's bound: epochs saturate here (a spoofed huge epoch cannot
# make honest robots send ones the world refuses)
FORGET_TICKS = 600  # claims not heard of for a minute are forgotten (bounded memory)

Claim = tuple[int, int]  # (epoch, leader id)


def claim_of(s: Seen) -> tuple[Claim, int, int] | None:
    """(claim, stamp, hops to its leader) a neighbour holds or relays, or None."""
    bc = s.bc
    if bc is None:
        return None
    if s.role == "leader":
        return (int(bc["epoch"]), s.id), int(bc["lseq"]), 0
    if bc.get("lid", -1) < 0 or bc.get("lh") is None:
        return None
    return (int(bc["epoch"]), int(bc["lid"])), int(bc["lseq"]), int(bc["hops"])


def candidate_rank(formed: bool, behind_m: float | None) -> int:
    """A candidate's rank, lower first: robots in formation before the others, then by how
    far behind the lost leader they were along its heading (0.1 m steps); unknown: last."""
    if behind_m is None:
        return NO_RANK - 1
    half = NO_RANK // 2
    return (0 if formed else half) + min(half - 2, max(0, int(behind_m * 10.0)))


def better(a: Claim, b: Claim) -> bool:
    """Claim a beats claim b: newer epoch, then lower leader id."""
    return (-a[0], a[1]) < (-b[0], b[1])


@dataclass
class Outcome:
    """What a robot's leadership view says this tick."""

    claim: Claim | None  # the claim to follow (a follower) or that I hold (a leader)
    relay: Seen | None  # the neighbour to take the leader heading from (followers)
    lead: bool  # I am (now) the leader
    became_leader: bool = False
    stepped_down: bool = False


@dataclass
class LeaderView:
    """One robot's leadership state: claims heard, and its election if one runs."""

    my_id: int
    leader: bool
    epoch: int = 0
    timeout_ticks: int = TIMEOUT_TICKS
    settle_ticks: int = SETTLE_TICKS
    grace_ticks: int = GRACE_TICKS
    retry_ticks: int = RETRY_TICKS
    lone_ticks: int = LONE_TICKS
    seen: dict[Claim, tuple[int, int]] = field(default_factory=dict)  # claim -> (stamp, tick grew)
    max_epoch: int = 0
    had_claim: bool = False
    first_tick: int | None = None
    alone_since: int | None = None  # tick since which I sense nobody
    lost_since: int | None = None  # tick since which I have had no live claim
    rank: int = NO_RANK  # my rank as a candidate, kept up to date by the robot
    # the election, while one runs
    e_epoch: int = -1  # epoch elected for (-1: no election)
    cand: int = -1
    crank: int = -1
    cand_since: int = 0
    e_started: int = 0

    @property
    def electing(self) -> bool:
        return self.e_epoch >= 0

    def update(self, tick: int, neighbours: list[Seen]) -> Outcome:
        if self.first_tick is None:
            self.first_tick = tick
        if neighbours:
            self.alone_since = None
        elif self.alone_since is None:
            self.alone_since = tick
        heard: dict[Claim, list[tuple[int, int, Seen]]] = {}
        seen_claims, me = self.seen, self.my_id
        for s in neighbours:  # claim_of, inlined: this loop runs N x neighbours per tick
            bc = s.bc
            if bc is None:
                continue
            if bc["role"] == "leader":
                claim, hops = (bc["epoch"], s.id), 0
            else:
                lid = bc["lid"]
                if lid < 0:
                    continue
                claim, hops = (bc["epoch"], lid), bc["hops"]
            if claim[1] == me:
                continue  # my own claim relayed back: live only while I lead, and I know
            stamp = bc["lseq"]
            got = heard.get(claim)
            if got is None:
                heard[claim] = [(stamp, hops, s)]
            else:
                got.append((stamp, hops, s))
            prev = seen_claims.get(claim)
            if prev is None or stamp > prev[0]:
                seen_claims[claim] = (stamp, tick)
                if claim[0] > self.max_epoch:
                    self.max_epoch = claim[0]
        self._forget(tick)
        # live: grew lately, heard this tick or not (a lost message is not a lost leader)
        live = [c for c, (_, grew) in self.seen.items() if tick - grew <= self.timeout_ticks]
        best: Claim | None = None
        for c in live:
            if best is None or better(c, best):
                best = c
        if self.leader:
            mine = (self.epoch, self.my_id)
            if best is not None and better(best, mine):
                self.leader = False
                return self._follow(best, heard, stepped_down=True)
            return Outcome(mine, None, lead=True)
        if best is not None:
            self.lost_since = None
            return self._follow(best, heard)
        if self.lost_since is None:
            self.lost_since = tick
        return self._elect(tick, neighbours)

    def _follow(self, best: Claim, heard: dict[Claim, list[tuple[int, int, Seen]]],
                stepped_down: bool = False) -> Outcome:
        self.e_epoch, self.cand, self.crank = -1, -1, -1
        self.had_claim = True
        self.epoch = best[0]
        relays = heard.get(best)
        if not relays:  # nobody relays it this tick: keep it, with no heading this tick
            return Outcome(best, None, lead=False, stepped_down=stepped_down)
        relay = min(relays, key=lambda t: (-t[0], t[1], t[2].range_m, t[2].id))[2]
        return Outcome(best, relay, lead=False, stepped_down=stepped_down)

    def _elect(self, tick: int, neighbours: list[Seen]) -> Outcome:
        assert self.first_tick is not None
        if self.alone_since is not None and tick - self.alone_since < self.lone_ticks:
            # nobody in range: no one to elect with. Wait (the robot heads back to where it
            # last knew the leader) rather than lead a part of one that may rejoin at once
            self.e_epoch, self.cand, self.crank = -1, -1, -1
            return Outcome(None, None, lead=False)
        if not self.electing:
            if not self.had_claim and tick - self.first_tick < self.grace_ticks:
                return Outcome(None, None, lead=False)
            assert self.lost_since is not None
            if self.rank >= NO_RANK // 2 and (self.had_claim
                                               or tick - self.lost_since < self.lone_ticks):
                # not in formation: I may be a straggler cut off while joining. I join an
                # election a formed robot started, but start none myself (one that never
                # heard a leader at all stands after lone_ticks: a swarm without one). A
                # straggler that led itself took the swarm over on meeting it again (its
                # epoch was newer), in fault-free runs
                self._join_better(tick, neighbours)
                if not self.electing:
                    return Outcome(None, None, lead=False)
            else:
                # after a lost leader, one epoch newer than any known, so the new claim beats
                # the dead one everywhere; a robot that never heard a leader has no claim to
                # beat and stands at the newest epoch it knows (0 at start): when it meets
                # the swarm, the swarm's leader (lower id at one epoch) keeps the lead. Robots
                # switched on late led themselves at epoch 1 and took the swarm over
                self._stand(tick, self.max_epoch + 1 if self.had_claim else self.max_epoch)
        elif tick - self.e_started >= self.retry_ticks:
            self._stand(tick, self.e_epoch + 1)
        self._join_better(tick, neighbours)
        if self.cand == self.my_id and tick - self.cand_since >= self.settle_ticks:
            self.leader = True
            self.epoch = self.e_epoch
            self.max_epoch = max(self.max_epoch, self.epoch)
            self.e_epoch, self.cand, self.crank = -1, -1, -1
            self.had_claim = True
            return Outcome((self.epoch, self.my_id), None, lead=True, became_leader=True)
        return Outcome(None, None, lead=False)

    def _join_better(self, tick: int, neighbours: list[Seen]) -> None:
        """Support the best candidate among mine (if I run an election) and my
        neighbours': higher election epoch, then lower rank, then lower id."""
        me = (-self.e_epoch, self.crank, self.cand) if self.electing else None
        for s in neighbours:
            bc = s.bc
            if bc is None or bc.get("cand", -1) < 0:
                continue
            other = (-int(bc["epoch"]), int(bc["crank"]), int(bc["cand"]))
            if me is None or other < me:
                me = other
        if me is not None and (-me[0], me[2]) != (self.e_epoch, self.cand):
            if not self.electing:
                self.e_started = tick
            self.e_epoch, self.crank, self.cand = min(-me[0], MAX_EPOCH), me[1], me[2]
            self.max_epoch = max(self.max_epoch, self.e_epoch - 1)
            self.cand_since = tick

    def _stand(self, tick: int, epoch: int) -> None:
        """Start (or restart) an election for `epoch`, standing myself."""
        self.e_epoch, self.cand, self.crank = min(epoch, MAX_EPOCH), self.my_id, self.rank
        self.cand_since = self.e_started = tick

    def _forget(self, tick: int) -> None:
        if len(self.seen) > 8:
            self.seen = {c: v for c, v in self.seen.items() if tick - v[1] <= FORGET_TICKS}

    def broadcast_fields(self) -> dict[str, Any]:
        """The election fields of my broadcast: `epoch` is the epoch of the claim I hold
        or follow, or during an election (`cand` >= 0) the epoch elected for."""
        epoch = self.e_epoch if self.electing else self.epoch
        return {"epoch": max(0, epoch), "cand": self.cand, "crank": self.crank}
