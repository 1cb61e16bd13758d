"""Anti-collision (pure): the speed cap, the tangent steering and their invariants."""

import math

from hypothesis import given
from hypothesis import strategies as st

from agents import avoidance
from agents.avoidance import (
    MARGIN_M,
    SAFE_DISTANCE_M,
    TANGENT_CLEAR_RAD,
    apply,
    speed_cap,
    steer_away,
)

DT = 0.1
W_MAX = 2.0
D = SAFE_DISTANCE_M + MARGIN_M


def test_a_robot_ahead_at_the_safe_distance_stops_forward_motion() -> None:
    assert speed_cap([(D, 0.0)], DT) == 0.0
    # half the gap above d_s + margin per step, head-on: (0.75 - 0.55) / (2 * 0.1)
    assert math.isclose(speed_cap([(0.75, 0.0)], DT), 1.0)


def test_the_extra_noise_margin_is_kept_ahead_and_abeam() -> None:
    """extra_m (noisy ranges) is added to every limit: ahead and nearly abeam."""
    assert speed_cap([(D + 0.04, 0.0)], DT, extra_m=0.04) == 0.0
    assert speed_cap([(D + 0.04, 0.0)], DT) > 0.0
    abeam = math.acos(0.01)  # cos below ABEAM_COS: the limit there is d_s itself
    assert speed_cap([(SAFE_DISTANCE_M + 0.04, abeam)], DT, extra_m=0.04) == 0.0
    assert speed_cap([(SAFE_DISTANCE_M + 0.04, abeam)], DT) > 0.0
    v, _ = apply(0.5, 0.0, [(D + 0.04, 0.0)], DT, W_MAX, extra_m=0.04)
    assert v == 0.0


def test_a_robot_abeam_or_behind_does_not_cap_speed() -> None:
    assert speed_cap([(D - 0.01, math.pi / 2)], DT) > 1e6
    assert speed_cap([(0.51, math.pi)], DT) == math.inf
    # nearly abeam at the margin's edge: free to drive on (it would otherwise deadlock) ...
    assert speed_cap([(D, -math.pi / 2 + 0.04)], DT) > 0.5
    # ... but never into d_s itself
    assert speed_cap([(SAFE_DISTANCE_M, -math.pi / 2 + 0.04)], DT) == 0.0


def test_robots_side_by_side_never_creep_inside_the_safe_distance() -> None:
    """Two robots abeam, each turning a little towards the other and driving on, tick after
    tick (the pattern that once crept to 0.499 m): the distance stays >= d_s."""
    a, b = [0.0, 0.0, math.pi / 2 - 0.03], [D, 0.0, math.pi / 2 + 0.03]
    for _ in range(400):
        moves = []
        for me, other in ((a, b), (b, a)):
            dx, dy = other[0] - me[0], other[1] - me[1]
            brg = math.atan2(dy, dx) - me[2]
            v, _ = apply(0.3, 0.0, [(math.hypot(dx, dy), brg)], DT, W_MAX)
            moves.append(v)
        for me, v in zip((a, b), moves, strict=True):
            me[0] += v * math.cos(me[2]) * DT
            me[1] += v * math.sin(me[2]) * DT
        assert math.hypot(a[0] - b[0], a[1] - b[1]) >= SAFE_DISTANCE_M - 1e-12


def test_the_tangent_towards_the_goal_is_taken() -> None:
    # a neighbour front-left at 0.55 m; the goal is further left: pass it keeping it on my
    # right (turn left, onto bearing + 90 deg), not on my left (turn right)
    turn, strength = steer_away([(0.55, 0.5)], goal_bearing=1.2)
    assert math.isclose(turn, 0.5 + math.pi / 2 + TANGENT_CLEAR_RAD) and strength > 0.8
    turn, _ = steer_away([(0.55, 0.5)], goal_bearing=-0.8)
    assert math.isclose(turn, 0.5 - math.pi / 2 - TANGENT_CLEAR_RAD)
    # no goal: a robot left of ahead is kept on my left
    turn, _ = steer_away([(0.55, 0.5)])
    assert math.isclose(turn, 0.5 - math.pi / 2 - TANGENT_CLEAR_RAD)
    assert steer_away([(0.9, 0.0)]) == (0.0, 0.0)  # beyond the steering range


def test_a_turn_on_the_spot_is_left_alone() -> None:
    # turning in place next to a neighbour moves nobody closer: no steering blended in
    assert apply(0.0, 1.3, [(0.55, 0.3)], DT, W_MAX) == (0.0, 1.3)


def test_a_blocked_robot_turns_onto_the_tangent() -> None:
    v, w = apply(0.4, 1.5, [(0.55, 0.3)], DT, W_MAX, goal_bearing=-1.0)
    assert v == 0.0  # touching distance ahead: no forward motion ...
    assert w < 0.0  # ... and it turns right (keeping the neighbour on its left), goal-ward


def test_steering_is_continuous_in_the_speed_wanted() -> None:
    # a robot asking for almost no speed is steered almost not at all (an all-or-nothing
    # blend chattered between two headings, tick after tick)
    _, w_small = apply(0.001, 1.0, [(0.6, 0.4)], DT, W_MAX)
    assert abs(w_small - 1.0) < 0.05


@given(v=st.floats(0.0, 0.5), w=st.floats(-2.0, 2.0),
       near=st.lists(st.tuples(st.floats(D, 3.0), st.floats(-math.pi, math.pi)),
                     min_size=1, max_size=6),
       goal=st.one_of(st.none(), st.floats(-math.pi, math.pi)))
def test_no_step_brings_a_robot_inside_the_safe_distance(
        v: float, w: float, near: list[tuple[float, float]], goal: float | None) -> None:
    """From at least d_s + margin, one step of the capped command never ends closer than
    d_s to a standing neighbour (the robot moves along its heading, eq. 1)."""
    v2, w2 = apply(v, w, near, DT, W_MAX, goal)
    assert v2 >= 0.0 and abs(w2) <= W_MAX
    for r, b in near:
        nx, ny = r * math.cos(b) - v2 * DT, r * math.sin(b)
        assert math.hypot(nx, ny) >= SAFE_DISTANCE_M


def test_module_constants_are_consistent() -> None:
    assert avoidance.STEER_RANGE_M > SAFE_DISTANCE_M + MARGIN_M
    assert 0.0 < avoidance.ABEAM_COS < 0.2
