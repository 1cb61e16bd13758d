"""The leader's route and how the leader follows it from its own odometry.

A route is a polyline of waypoints given relative to the leader's start, in the compass
frame (+x east, +y north). The leader has no global position: it dead-reckons its offset
from its start by integrating its own applied commands with its compass heading, exactly as
the world integrates eq. (1), so the estimate is exact in the noise-free emulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from model.kinematics import wrap_scalar
from model.routes import (  # noqa: F401  (re-exported: the robot's route tools)
    LONG_ROUTE_M,
    ROUTE_NAMES,
    named_route,
    point_at,
    route_length,
    straight_route,
    uturn_route,
)

LEADER_SPEED_MPS = 0.25  # half the followers' v_max, so followers can catch up (docs/method.md)
WAYPOINT_TOLERANCE_M = 0.2
FINAL_TOLERANCE_M = 0.02  # the last waypoint is reached this closely
LEADER_DECEL_MPS2 = 0.01  # the leader brakes this gently at the end of its route: followers
# track a decelerating slot with a lag of about decel / K_i (~6 mm at the default gains)
LOOKAHEAD_GAIN = 2.0  # heading-error gain of the leader's steering, 1/s

@dataclass
class RouteFollower:
    """Leader steering along a waypoint polyline from dead-reckoned odometry."""

    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float = LEADER_SPEED_MPS
    x: float = 0.0
    y: float = 0.0
    index: int = 1  # next waypoint
    progress_m: float = 0.0  # distance travelled along the route

    @property
    def done(self) -> bool:
        return self.index >= len(self.waypoints)

    def remaining_m(self) -> float:
        if self.done:
            return 0.0
        wx, wy = self.waypoints[self.index]
        rem = math.hypot(wx - self.x, wy - self.y)
        for a, b in zip(self.waypoints[self.index:], self.waypoints[self.index + 1:], strict=False):
            rem += math.hypot(b[0] - a[0], b[1] - a[1])
        return rem

    def command(self, heading: float, w_max: float) -> tuple[float, float]:
        """(v, w) towards the next waypoint; (0, 0) once the route is done."""
        while not self.done:
            wx, wy = self.waypoints[self.index]
            last = self.index == len(self.waypoints) - 1
            tol = FINAL_TOLERANCE_M if last else WAYPOINT_TOLERANCE_M
            if math.hypot(wx - self.x, wy - self.y) > tol:
                break
            self.index += 1
        if self.done:
            return (0.0, 0.0)
        wx, wy = self.waypoints[self.index]
        err = wrap_scalar(math.atan2(wy - self.y, wx - self.x) - heading)
        w = max(-w_max, min(w_max, LOOKAHEAD_GAIN * err))
        v = self.speed_mps * max(0.0, math.cos(err))
        v = min(v, math.sqrt(2.0 * LEADER_DECEL_MPS2 * self.remaining_m()))
        return (v, w)

    def goal_bearing(self, heading: float) -> float | None:
        """Bearing (rad, in the leader's frame) of the waypoint it steers for; None once
        the route is done."""
        if self.done:
            return None
        wx, wy = self.waypoints[self.index]
        return wrap_scalar(math.atan2(wy - self.y, wx - self.x) - heading)

    def resume_at(self, progress_m: float) -> None:
        """Take over the route at `progress_m` along it (a newly elected leader): my odometry
        is set to that route point, so I follow the rest of the route shifted to where I
        am, with the swarm, rather than driving back to the lost leader's line."""
        self.progress_m = max(0.0, progress_m)
        self.x, self.y, self.index = point_at(self.waypoints, self.progress_m)

    def integrate(self, v: float, heading: float, dt_s: float) -> None:
        """Odometry: the same Euler step the world applies (eq. 1)."""
        self.x += v * math.cos(heading) * dt_s
        self.y += v * math.sin(heading) * dt_s
        self.progress_m += v * dt_s
