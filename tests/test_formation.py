"""Role cascade and target choice (pure), and the V validity checker."""

import math

from hypothesis import example, given
from hypothesis import strategies as st

from agents.formation import Seen, select_target, side_from_leader
from model.geometry import LEFT, RIGHT
from world.metrics import convergence_step, v_problems

NORTH = math.pi / 2


def bc(side: int, target: int = -1, tdist: float = -1.0, role: str = "follower",
       formed: bool = True) -> dict:  # type: ignore[type-arg]
    return {"role": role, "heading": NORTH, "side": side, "lh": NORTH, "lseq": 1, "hops": 1,
            "target": target, "tdist": tdist, "prog": 0.0, "formed": formed, "lx": 0.0,
            "ly": 0.0, "epoch": 0, "lid": 0, "cand": -1, "crank": -1,
            "chain": 0, "wll": -1, "wlr": -1}


def seen_at(i: int, dx: float, dy: float, b: dict, heading: float = NORTH) -> Seen:  # type: ignore[type-arg]
    return Seen(i, math.hypot(dx, dy), math.atan2(dy, dx) - heading, b)


def test_side_from_leader() -> None:
    # I sit east of a leader heading north: I am on its right
    lead = seen_at(0, -2.0, 1.0, bc(0, role="leader"))
    assert side_from_leader(lead, NORTH, NORTH) == RIGHT
    lead = seen_at(0, 2.0, 1.0, bc(0, role="leader"))
    assert side_from_leader(lead, NORTH, NORTH) == LEFT


def test_follows_closest_free_robot_ahead() -> None:
    leader = seen_at(0, -1.4, 1.4, bc(0, role="leader"))
    mate = seen_at(1, -0.7, 0.7, bc(RIGHT, target=0, tdist=1.0))
    behind = seen_at(2, 0.7, -0.7, bc(RIGHT))
    t = select_target(5, RIGHT, NORTH, NORTH, [leader, mate, behind], None)
    assert t is not None and t.id == 1  # the leader is taken by robot 1, who is closer


def test_other_wing_never_followed() -> None:
    other = seen_at(1, -0.7, 0.7, bc(LEFT))
    assert select_target(5, RIGHT, NORTH, NORTH, [other], None) is None


def test_unformed_robot_not_a_new_target() -> None:
    mate = seen_at(1, -0.7, 0.7, bc(RIGHT, target=0, formed=False))
    assert select_target(5, RIGHT, NORTH, NORTH, [mate], None) is None
    t = select_target(5, RIGHT, NORTH, NORTH, [mate], 1)  # but an incumbent keeps it
    assert t is not None and t.id == 1


def test_closer_claimant_wins() -> None:
    mate = seen_at(1, -0.7, 0.7, bc(RIGHT, target=0, tdist=1.0))
    rival = seen_at(2, 0.1, -0.1, bc(RIGHT, target=1, tdist=0.5))  # closer to 1 than I am
    assert select_target(5, RIGHT, NORTH, NORTH, [mate, rival], 1) is None


def test_v_problems() -> None:
    sides = {1: RIGHT, 2: RIGHT, 3: LEFT, 4: RIGHT}
    assert v_problems(0, {1: 0, 2: 1, 3: 0, 4: 2}, sides) == []
    assert any("two followers" in p for p in v_problems(0, {1: 0, 2: 1, 3: 0, 4: 1}, sides))
    assert any("nobody" in p for p in v_problems(0, {1: 0, 2: None, 3: 0, 4: 2}, sides))
    assert any("cycle" in p for p in v_problems(0, {1: 2, 2: 1, 3: 0, 4: 2}, sides))
    assert any("another wing" in p for p in v_problems(0, {1: 0, 2: 1, 3: 1, 4: 2}, sides))


def test_convergence_step() -> None:
    assert convergence_step([1.0, 0.5, 0.05, 0.2, 0.05, 0.04]) == 4
    assert convergence_step([0.05, float("nan"), 0.05]) == 2
    assert convergence_step([1.0, 0.5]) is None


def test_wing_lengths_flow_back_along_each_wing() -> None:
    from agents.formation import chain_behind

    behind = {**bc(LEFT, target=7), "chain": 4}  # a formed left robot following me (7)
    other = {**bc(LEFT, target=3), "chain": 9}  # follows someone else
    unformed = {**bc(LEFT, target=7, formed=False), "chain": 0}
    seen = [seen_at(1, 0.0, -1.0, behind), seen_at(2, 1.0, -1.0, other),
            seen_at(5, -1.0, -1.0, unformed)]
    assert chain_behind(7, LEFT, seen) == 4
    assert chain_behind(7, RIGHT, seen) == 0


@example(along_m=8.0, lat_m=1.5 - 1e-6, side=RIGHT, own=0.0)  # on the corridor's edge
@given(along_m=st.floats(-3.0, 30.0), lat_m=st.floats(-6.0, 6.0),
       side=st.sampled_from([LEFT, RIGHT]), own=st.floats(-math.pi, math.pi))
def test_the_join_point_lies_outside_the_corridor_and_is_never_where_i_stand(
        along_m: float, lat_m: float, side: int, own: float) -> None:
    """A waiting robot anywhere behind the leader (no formed robot sensed: the tail is the
    leader) heads for a point off the wing line by at least the corridor's half-width, and
    is never told to stay where it is (a goal on the corridor's edge held robots still)."""
    from agents.formation import (
        CORRIDOR_M,
        JOIN_BEYOND_M,
        JOIN_OUTSIDE_M,
        join_point,
        wing_direction,
    )

    lh = NORTH
    wd = wing_direction(lh, side)
    out = wd - side * math.pi / 2.0
    me = (along_m * math.cos(wd) + lat_m * math.cos(out),
          along_m * math.sin(wd) + lat_m * math.sin(out))  # from the leader
    if me[1] > -2.0:  # ahead of or beside the leader: the way round it applies instead
        return
    gx, gy = join_point((-me[0], -me[1]), lh, side, own, [])
    jx, jy = me[0] + gx, me[1] + gy  # the goal, from the leader
    lat = jx * math.cos(out) + jy * math.sin(out)
    assert abs(lat) >= min(CORRIDOR_M, JOIN_OUTSIDE_M) - 1e-9
    assert math.hypot(gx, gy) > 0.1 or math.isclose(
        jx * math.cos(wd) + jy * math.sin(wd), JOIN_BEYOND_M, abs_tol=0.2)
