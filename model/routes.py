"""The leader's routes: polylines of waypoints relative to the leader's start, in the compass
frame (+x east, +y north), by name; and where a distance along one lands (pure geometry)."""

from __future__ import annotations

import math

ROUTE_NAMES = ("straight", "uturn", "long")
LONG_ROUTE_M = 100.0  # "long": the leader still moves when a swarm of 51 has formed (~220 s)


def straight_route(length_m: float = 20.0) -> tuple[tuple[float, float], ...]:
    """The paper's (5,5) -> (5,25): 20 m along +y from the start."""
    return ((0.0, 0.0), (0.0, length_m))


def uturn_route(leg_m: float = 15.0, radius_m: float = 3.0, n_arc: int = 12) -> tuple[
        tuple[float, float], ...]:
    """Up +y for leg_m, a half circle of radius_m turning right (clockwise), back down -y."""
    pts = [(0.0, 0.0), (0.0, leg_m)]
    for i in range(1, n_arc + 1):
        a = math.pi * i / n_arc
        pts.append((radius_m - radius_m * math.cos(a), leg_m + radius_m * math.sin(a)))
    pts.append((2.0 * radius_m, 0.0))
    return tuple(pts)


def named_route(name: str) -> tuple[tuple[float, float], ...]:
    if name == "straight":
        return straight_route()
    if name == "uturn":
        return uturn_route()
    if name == "long":
        return straight_route(LONG_ROUTE_M)
    raise ValueError(f"unknown route {name!r}; choose one of {', '.join(ROUTE_NAMES)}")


def point_at(waypoints: tuple[tuple[float, float], ...],
             progress_m: float) -> tuple[float, float, int]:
    """(x, y, index of the next waypoint) `progress_m` along the polyline; past its end:
    the last waypoint and len(waypoints)."""
    left = max(0.0, progress_m)
    for i in range(1, len(waypoints)):
        (ax, ay), (bx, by) = waypoints[i - 1], waypoints[i]
        seg = math.hypot(bx - ax, by - ay)
        if left <= seg:
            f = 0.0 if seg == 0.0 else left / seg
            return (ax + f * (bx - ax), ay + f * (by - ay), i)
        left -= seg
    return (waypoints[-1][0], waypoints[-1][1], len(waypoints))


def route_length(waypoints: tuple[tuple[float, float], ...]) -> float:
    return sum(math.hypot(b[0] - a[0], b[1] - a[1])
               for a, b in zip(waypoints, waypoints[1:], strict=False))
