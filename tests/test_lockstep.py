"""The one tick loop and the lockstep exchange rules (world/lockstep.py), with no process:
a fake clock, a fake exchange, outboxes made by real robots' encoders."""

from __future__ import annotations

from typing import Any

import pytest

from model.faultplan import Crash, FaultPlan, Pause
from model.spec import spec_for
from wire import keys
from wire.messages import encode, outbox_message
from world.lockstep import TICK_WINDOW, Counters, Liveness, Mailbox, TickLoop

RUN = "t1"


def valid_outbox(rid: int, tick: int) -> bytes:
    """An outbox exactly as a robot would send it (the real Robot encoder)."""
    from agents.config import robot_config
    from agents.robot import Robot
    from wire.messages import decode_inbox
    from world.world import World, WorldConfig

    spec = spec_for(3, 10, 1)
    w = World(WorldConfig(n_robots=3), 1)
    robot = Robot(rid, robot_config(spec), 1, leader=rid == 0)
    inbox = decode_inbox(w.inbox_bytes([rid])[rid])
    out = robot.step({**inbox, "tick": tick})
    return encode(outbox_message(out))


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.01  # every look at the clock moves it on: waits end
        return self.t


@pytest.fixture
def mail() -> Mailbox:
    return Mailbox(Counters(), 3, RUN, FakeClock())


def test_an_outbox_counts_once_on_its_own_key_for_an_open_tick(mail: Mailbox) -> None:
    mail.open(0)
    assert mail.on_sample(keys.robot_out(RUN, 1), valid_outbox(1, 0)) is None
    mail.on_sample(keys.robot_out(RUN, 1), valid_outbox(1, 0))  # a second one
    assert mail.c.duplicate == 1 and mail.conflicts == {1: 1}
    line = mail.on_sample(keys.robot_out(RUN, 2), valid_outbox(1, 0))  # robot 1 on 2's key
    assert mail.c.invalid == 1 and line is not None and "dropped" in line
    assert mail.on_sample(keys.robot_out(RUN, 2), valid_outbox(1, 0)) is None  # logged once
    mail.on_sample(keys.robot_out("other", 1), valid_outbox(1, 0))  # another run's key
    assert mail.c.invalid == 3
    outs = mail.take(0, realtime=False, alive={0, 1, 2})
    assert set(outs) == {1} and mail.c.delivered == 1


def test_ticks_ahead_of_the_open_one_or_the_window_are_refused(mail: Mailbox) -> None:
    mail.open(2)
    mail.on_sample(keys.robot_out(RUN, 0), valid_outbox(0, 3))  # not opened yet
    assert mail.c.invalid == 1
    mail.open(100)
    mail.on_sample(keys.robot_out(RUN, 0), valid_outbox(0, TICK_WINDOW + 5))
    assert mail.c.invalid == 2 and "too far ahead" in "".join(mail.c.invalid_reasons)


def test_an_outbox_after_its_tick_is_late_and_not_integrated(mail: Mailbox) -> None:
    mail.open(0)
    assert mail.take(0, realtime=False, alive={0}) == {}
    mail.on_sample(keys.robot_out(RUN, 0), valid_outbox(0, 0))
    assert mail.c.late == 1
    mail.open(1)
    assert mail.take(1, realtime=False, alive={0}) == {}  # lockstep never reuses it


def test_real_time_keeps_the_latest_command_for_a_window(mail: Mailbox) -> None:
    mail.open(0)
    mail.on_sample(keys.robot_out(RUN, 0), valid_outbox(0, 0))
    assert mail.take(0, realtime=True, alive={0})[0]["tick"] == 0
    mail.open(TICK_WINDOW)
    assert mail.take(1, realtime=True, alive={0})[0]["tick"] == 0  # kept
    assert mail.take(TICK_WINDOW + 1, realtime=True, alive={0}) == {}  # too old
    assert mail.take(2, realtime=True, alive=set()) == {}  # gone: says nothing


def test_lockstep_wait_ends_when_every_live_robot_answered_or_at_the_deadline(
        mail: Mailbox) -> None:
    mail.open(0)
    mail.on_sample(keys.robot_out(RUN, 0), valid_outbox(0, 0))
    assert mail.wait_all(0, {0}, lambda: {0, 1}, deadline=10.0)
    assert not mail.wait_all(0, {0, 1}, lambda: {0, 1}, deadline=0.5)  # 1 never answers
    assert mail.wait_all(0, {0, 1}, lambda: {0}, deadline=0.5)  # 1 left the bus: not waited


def test_missing_robots_are_counted_per_tick() -> None:
    c = Counters()
    outs: dict[int, Any] = {0: {"tick": 4}, 1: {"tick": 3}}  # 1's is an older command
    assert c.tally(4, {0, 1, 2}, outs) == 2
    assert c.tally(5, {0}, {0: {"tick": 5}}) == 0
    assert (c.missed, c.late_ticks) == (2, 1)


def test_liveness_follows_tokens_and_counts_ups() -> None:
    lv = Liveness(3)
    lv.on_sample(keys.alive_robot(RUN, 1), True, 0)
    lv.on_sample(keys.alive_robot(RUN, 1), False, 5)
    lv.on_sample(keys.alive_robot(RUN, 1), True, 6)
    lv.on_sample(keys.alive_robot(RUN, 9), True, 6)  # not a robot of this run
    assert lv() == {1} and lv.up_count(1) == 2
    assert [e["event"] for e in lv.events] == ["up", "down", "up"]


class Recorded:
    """A fake exchange that logs what the loop asks; real Robot objects answer (except the
    `quiet` ones, which say nothing)."""

    def __init__(self, quiet: frozenset[int] = frozenset()) -> None:
        from agents.config import robot_config
        from agents.robot import Robot

        cfg = robot_config(spec_for(4, 10, 1))
        self.robots = {i: Robot(i, cfg, 1, leader=i == 0) for i in range(4)}
        self.quiet = quiet
        self.faults: list[tuple[int, str, list[int]]] = []
        self.ticks: list[list[int]] = []

    def live(self) -> set[int]:
        return {0, 1, 2, 3}

    def on_fault(self, tick: int, ev: dict[str, Any]) -> None:
        self.faults.append((tick, ev["kind"], ev["ids"]))

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Any]:
        from wire.messages import decode_inbox

        self.ticks.append(sorted(inboxes))
        return {i: self.robots[i].step(decode_inbox(data)) for i, data in inboxes.items()
                if i not in self.quiet}


def test_the_loop_serves_only_running_robots_and_hands_faults_to_the_engine() -> None:
    plan = FaultPlan((Crash(2, (3,)), Pause(1, (2,), until=3)))
    loop = TickLoop(spec_for(4, 5, 1, faults=plan), None, "test")
    ex = Recorded()
    for k in range(5):
        loop.step(k, ex)
    assert ex.ticks == [[0, 1, 2, 3], [0, 1, 3], [0, 1], [0, 1, 2], [0, 1, 2]]
    assert (1, "pause", [2]) in ex.faults and (2, "crash", [3]) in ex.faults
    assert (3, "resume", [2]) in ex.faults
    s = loop.summary({"steps_per_s": 0.0})
    assert s["steps"] == 5 and s["interrupted"] is False and s["mode"] == "test"


def test_a_silent_robot_stands_still() -> None:
    loop = TickLoop(spec_for(4, 20, 1), None, "test")
    start = loop.world.poses.copy()
    ex = Recorded(quiet=frozenset({2}))
    for k in range(20):
        loop.step(k, ex)
    assert (loop.world.poses[2] == start[2]).all()
    assert not (loop.world.poses[0] == start[0]).all()  # the leader drove on


def test_a_summary_of_an_unfinished_run_says_so() -> None:
    loop = TickLoop(spec_for(4, 10, 1), None, "test")
    for k in range(4):
        loop.step(k, Recorded())
    s = loop.summary({"steps_per_s": 0.0})
    assert s["steps"] == 4 and s["interrupted"] is True


def test_deferred_scoring_gives_the_same_run(tmp_path: Any) -> None:
    """step_deferred + its Scoring run one tick later (as the world process does) write the
    same CSVs and summary as step, under faults that take bodies out mid-run."""
    from launcher.engine import RobotObjects

    plan = FaultPlan((Crash(20, (3,), remove=True), Pause(30, (4,), until=40)))
    spec = spec_for(7, 60, 2, faults=plan)
    outs = {}
    for mode in ("step", "deferred"):
        out = tmp_path / mode
        loop = TickLoop(spec, out, "inprocess")
        robots = RobotObjects(spec, loop.world.ids, None)
        pending = None
        for k in range(spec.steps):
            if mode == "step":
                loop.step(k, robots)
                continue
            snap = loop.step_deferred(k, robots)
            if pending is not None:
                pending()
            pending = snap
        if pending is not None:
            pending()
        s = loop.summary({"steps_per_s": 0.0, "wall_s": 0.0})
        outs[mode] = (s, {f: (out / f).read_bytes() for f in ("swarm.csv", "robots.csv",
                                                             "poses.csv")})
    assert outs["step"] == outs["deferred"]
    assert outs["step"][0]["steps"] == 60
