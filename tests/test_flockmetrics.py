"""world.flockmetrics: order parameter, cohesion radius, groups of the sensing graph."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from world.flockmetrics import FlockSeries, cohesion_radius, group_count, order_parameter
from world.sensing import is_connected


def test_order_parameter() -> None:
    assert order_parameter(np.array([0.3, 0.3, 0.3])) == 1.0
    assert order_parameter(np.array([0.0, math.pi])) < 1e-12
    assert math.isclose(order_parameter(np.array([0.0, math.pi / 2])), math.sqrt(0.5))
    assert math.isnan(order_parameter(np.array([])))


def test_cohesion_radius_is_the_largest_distance_to_the_centroid() -> None:
    xy = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 3.0]])  # centroid (1, 1)
    assert math.isclose(cohesion_radius(xy), 2.0)
    assert cohesion_radius(np.array([[5.0, 5.0]])) == 0.0


def test_group_count() -> None:
    line = np.array([[0.0, 0, 0], [9.0, 0, 0], [18.0, 0, 0], [40.0, 0, 0]])
    assert group_count(line) == 2  # 0-1-2 chained at 9 m, 3 alone
    assert group_count(line, range_m=8.0) == 4
    assert group_count(line[:0]) == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 40), st.floats(0, 40)), min_size=1, max_size=15))
def test_one_group_exactly_when_connected(pts: list[tuple[float, float]]) -> None:
    p = np.array([[x, y, 0.0] for x, y in pts])
    assert (group_count(p) == 1) == is_connected(p, 10.0)


def test_series_counts_fragmented_steps_over_present_robots() -> None:
    apart = np.array([[0.0, 0, 0], [30.0, 0, 0], [1.0, 0, 0]])
    f = FlockSeries()
    f.add(apart)
    f.add(apart, np.array([True, False, True]))  # robot 1 gone: one group
    s = f.summary(apart, np.array([True, False, True]), 1.0)
    assert f.groups == [2, 1] and s["fragmented_steps"] == 1 and s["groups_final"] == 1
    assert s["groups_max"] == 2 and s["fragmented_fraction"] == 0.5
