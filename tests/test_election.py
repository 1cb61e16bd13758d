"""Leader election (agents.election), pure: robots on a message graph, one tick per hop."""

from __future__ import annotations

from typing import Any

import hypothesis.strategies as st
from hypothesis import given, settings

from agents.election import (
    GRACE_TICKS,
    LONE_TICKS,
    SETTLE_TICKS,
    TIMEOUT_TICKS,
    LeaderView,
    better,
    candidate_rank,
)
from agents.formation import Seen


class Net:
    """Robots whose LeaderViews hear, each tick, last tick's broadcasts of their graph
    neighbours: the relay the robots do (a follower relays its claim's freshest stamp)."""

    def __init__(self, n: int, edges: set[tuple[int, int]], leader: int = 0) -> None:
        self.views = {i: LeaderView(i, leader=(i == leader)) for i in range(n)}
        for i, v in self.views.items():
            v.rank = i  # deterministic ranks: lower id first
        self.edges = edges
        self.alive = set(range(n))
        self.bc: dict[int, dict[str, Any]] = {}
        self.relayed: dict[int, tuple[int, int]] = {}  # i -> (stamp, hops) of its claim
        self.tick = 0

    def linked(self, a: int, b: int) -> bool:
        return (a, b) in self.edges or (b, a) in self.edges

    def step(self) -> None:
        new: dict[int, dict[str, Any]] = {}
        for i in sorted(self.alive):
            seen = [Seen(j, 1.0, 0.0, self.bc[j]) for j in sorted(self.alive)
                    if j != i and j in self.bc and self.linked(i, j)]
            out = self.views[i].update(self.tick, seen)
            f = self.views[i].broadcast_fields()
            if out.lead:
                new[i] = {"role": "leader", "lh": 0.0, "lid": i, "lseq": self.tick, "hops": 0, **f}
            elif out.claim is not None and out.relay is not None:
                rb = out.relay.bc
                assert rb is not None
                new[i] = {"role": "follower", "lh": 0.0, "lid": out.claim[1],
                          "lseq": rb["lseq"], "hops": rb["hops"] + 1, **f}
            else:
                new[i] = {"role": "follower", "lh": None, "lid": -1, "lseq": -1, "hops": -1, **f}
        self.bc = new
        self.tick += 1

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.step()

    def leaders(self) -> set[int]:
        return {i for i in self.alive if self.views[i].leader}

    def followed(self, i: int) -> int:
        return int(self.bc[i]["lid"])


def line(n: int) -> set[tuple[int, int]]:
    return {(i, i + 1) for i in range(n - 1)}


def test_claim_order_newer_epoch_then_lower_id() -> None:
    assert better((2, 5), (1, 0))
    assert better((1, 0), (1, 3))
    assert not better((0, 0), (1, 9))


def test_candidate_rank_puts_formed_robots_first_then_the_front() -> None:
    assert candidate_rank(True, 3.0) < candidate_rank(False, 0.5)
    assert candidate_rank(True, 0.7) < candidate_rank(True, 1.4)
    assert candidate_rank(True, -2.0) == candidate_rank(True, 0.0)  # ahead counts as front
    assert candidate_rank(False, None) > candidate_rank(False, 1e6)


def test_followers_adopt_the_leader_claim_hop_by_hop() -> None:
    net = Net(6, line(6))
    net.run(7)
    assert net.leaders() == {0}
    assert all(net.followed(i) == 0 for i in range(6))
    assert [net.bc[i]["hops"] for i in range(6)] == [0, 1, 2, 3, 4, 5]


def test_lost_leader_is_replaced_by_exactly_one_of_the_next_epoch() -> None:
    net = Net(6, line(6))
    net.run(20)
    net.alive.discard(0)
    killed_at = net.tick
    while net.leaders() == set():
        net.step()
        assert net.tick - killed_at < TIMEOUT_TICKS + SETTLE_TICKS + 10
    assert net.leaders() == {1}  # the best rank (lowest here)
    assert net.views[1].epoch == 1
    net.run(10)
    assert net.leaders() == {1}
    assert all(net.followed(i) == 1 and net.bc[i]["epoch"] == 1 for i in net.alive)
    assert all(net.bc[i]["cand"] == -1 for i in net.alive)  # the election is over


def test_a_dead_leaders_claim_is_never_adopted_again() -> None:
    net = Net(4, line(4))
    net.run(10)
    net.alive.discard(0)
    net.run(60)
    assert all(net.followed(i) != 0 for i in net.alive)


def test_partition_gives_one_leader_per_part_and_healing_one_in_all() -> None:
    net = Net(8, line(8))
    net.run(15)
    net.edges = line(8) - {(3, 4)}  # cut between 3 and 4: {0..3} keeps 0, {4..7} elects
    net.run(TIMEOUT_TICKS + SETTLE_TICKS + 20)
    assert net.leaders() == {0, 4}
    assert {net.followed(i) for i in range(4)} == {0}
    assert {net.followed(i) for i in range(4, 8)} == {4}
    net.edges = line(8)  # healed: the newer epoch (4's) wins everywhere
    net.run(20)
    assert net.leaders() == {4}
    assert {net.followed(i) for i in range(8)} == {4}


def test_a_candidate_that_dies_mid_election_is_replaced() -> None:
    net = Net(5, line(5))
    net.run(10)
    net.alive.discard(0)
    net.run(TIMEOUT_TICKS + 3)  # electing; 1 is the best candidate
    net.alive.discard(1)
    net.run(120)
    assert len(net.leaders()) == 1
    (lead,) = net.leaders()
    assert all(net.followed(i) == lead for i in net.alive)


@settings(max_examples=25, deadline=None)
@given(st.integers(4, 12), st.data())
def test_any_connected_graph_elects_exactly_one_leader(n: int, data: st.DataObject) -> None:
    """A random tree plus extra links: kill the leader, one leader among the rest."""
    edges = {(data.draw(st.integers(0, i - 1)), i) for i in range(1, n)}
    extra = data.draw(st.sets(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                              max_size=n))
    edges |= {(a, b) for a, b in extra if a != b}
    net = Net(n, edges)
    net.run(n + 5)
    victim = 0
    net.alive.discard(victim)
    # the rest may now be split into parts; one leader per part
    parts: list[set[int]] = []
    for i in sorted(net.alive):
        if any(i in p for p in parts):
            continue
        part, todo = {i}, [i]
        while todo:
            a = todo.pop()
            for b in net.alive - part:
                if net.linked(a, b):
                    part.add(b)
                    todo.append(b)
        parts.append(part)
    net.run(TIMEOUT_TICKS + SETTLE_TICKS + 2 * n + 10)
    for part in parts:
        if len(part) == 1:
            continue  # a robot alone waits LONE_TICKS first (test_a_lone_robot_...)
        leads = net.leaders() & part
        assert len(leads) == 1, (parts, net.leaders())
        (lead,) = leads
        assert all(net.followed(i) == lead for i in part)


def test_a_lone_robot_waits_before_it_leads_itself() -> None:
    net = Net(3, line(3))
    net.run(10)
    net.edges = {(0, 1)}  # 2 hears nobody now
    net.run(TIMEOUT_TICKS + SETTLE_TICKS + 20)
    assert net.leaders() == {0}  # a straggler does not lead a part of one at once ...
    net.run(LONE_TICKS)
    assert net.leaders() == {0, 2}  # ... but in the end it is a part, with its leader


def test_stragglers_cut_off_never_lead_themselves() -> None:
    """Robots that were not in formation when they lost the leader start no election, ever
    (they head back; one that led itself took the swarm over when it met it again), but
    join one a formed robot starts."""
    from agents.election import NO_RANK

    net = Net(4, line(4))
    net.run(10)
    for i in (2, 3):
        net.views[i].rank = NO_RANK - 1  # not in formation
    net.edges = {(0, 1)}  # 2 and 3 hear only each other now
    net.edges |= {(2, 3)}
    net.run(TIMEOUT_TICKS + SETTLE_TICKS + 3 * LONE_TICKS)
    assert net.leaders() == {0}
    net.views[3].rank = 5  # a formed robot among them (it was in formation before the cut)
    net.run(TIMEOUT_TICKS + SETTLE_TICKS + 20)
    assert net.leaders() == {0, 3}


def test_a_robot_switched_on_late_leads_its_part_but_yields_to_the_swarm() -> None:
    """Robots 3 and 4 never hear the swarm's leader (0): after the grace period one leads
    them, at epoch 0 (it has no dead claim to beat), so when the parts meet the swarm's
    leader keeps the lead (same epoch, lower id) instead of being taken over."""
    net = Net(5, {(0, 1), (1, 2), (3, 4)})
    net.run(GRACE_TICKS + SETTLE_TICKS + 10)
    assert net.leaders() == {0, 3}
    assert net.views[3].epoch == 0
    net.edges |= {(2, 3)}
    net.run(TIMEOUT_TICKS + 20)
    assert net.leaders() == {0}
    assert all(net.followed(i) == 0 for i in range(1, 5))


def test_epochs_saturate_at_the_wire_bound() -> None:
    from wire.messages import BC_SPEC

    v = LeaderView(3, leader=False)
    v.update(0, [])
    v.max_epoch = BC_SPEC["epoch"][2]  # a spoofed claim at the wire's largest epoch
    v.grace_ticks = 0
    v.lone_ticks = 0
    v.rank = 0
    v.update(1, [Seen(4, 1.0, 0.0, None)])
    assert v.electing and v.e_epoch <= BC_SPEC["epoch"][2]
    assert v.broadcast_fields()["epoch"] <= BC_SPEC["epoch"][2]
