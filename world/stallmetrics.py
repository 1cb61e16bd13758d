"""Who is not at a slot, and who is stalled, from ground truth (docs/outputs.md, summary.json
`slots` and `stalled`). Pure: numpy and the standard library.

At its slot: a follower is at its slot at the end of a run when the distance between its
true position and the slot eq. (3) puts behind the true pose of the robot it says it
follows, on the wing it says it is on (l_d = 1 m, phi_d by wing), is at most AT_SLOT_M at
the last scored tick, and the robot it follows is itself running (judged) at the end.
AT_SLOT_M is one robot diameter (0.3 m): a robot kept off its slot by a body (a dead one, or
a neighbour) is at least that far from it, while a follower still closing the last
centimetres of a V that just formed is not flagged. The convergence threshold (0.1 m) would
be stricter: it turns `valid_v` false in six golden runs (n5, n11-drop-kill and
n9-noise-filter, both engines: followers 0.10-0.30 m off at runs that end a few seconds
after forming), so it is not the default; `slots.errors_m` lists every judged follower's
slot error for any stricter reading.

Stalled (over the last STALL_WINDOW_S of the run, for the robots served at every tick of it):
- still: a follower whose true position stayed within STALL_RADIUS_M of its mean position
  over the window while it is not at its slot at the end (off it, following a robot that
  is not running, or following nobody; the leader has no slot: it is
  never "still", a leader standing at its route's end is done, not stuck);
- flipping: any robot whose commanded turn rate w changed sign between at least FLIP_SHARE
  of the consecutive ticks of the window, both sides at least FLIP_W_MIN in magnitude
  (the heading chatter of a robot wedged between bodies: it turns left, right, left...).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from model.kinematics import DT_S, ROBOT_RADIUS_M

AT_SLOT_M = 2.0 * ROBOT_RADIUS_M  # 0.3 m, one robot diameter: within it, a follower is at its slot
STALL_WINDOW_TICKS = 50  # 5 s of 0.1 s ticks
STALL_RADIUS_M = 0.05  # still: every position of the window within this of their mean
FLIP_SHARE = 0.8  # flipping: w changed sign in at least this share of the window's steps
FLIP_W_MIN = 0.1  # rad/s: a sign change counts when both turn rates are at least this


class StallWatch:
    """The last STALL_WINDOW_TICKS ticks of true positions and commanded turn rates."""

    def __init__(self, window: int = STALL_WINDOW_TICKS) -> None:
        self.window = window
        self.xy: deque[np.ndarray] = deque(maxlen=window)
        self.w: deque[dict[int, float]] = deque(maxlen=window)

    def record(self, poses: np.ndarray, outs: dict[int, dict[str, Any]]) -> None:
        self.xy.append(np.array(poses[:, :2], dtype=float))
        self.w.append({i: float(o["cmd"][1]) for i, o in outs.items()})

    def served_throughout(self) -> set[int]:
        """Robots with an outbox at every tick of a full window (none if the run is shorter)."""
        if len(self.w) < self.window:
            return set()
        common = set(self.w[0])
        for d in self.w:
            common &= set(d)
        return common

    def moved_m(self, i: int) -> float:
        """Largest distance of robot i over the window from its mean position."""
        p = np.array([xy[i] for xy in self.xy])
        return float(np.hypot(*(p - p.mean(axis=0)).T).max())

    def flip_share(self, i: int) -> float:
        """Share of the window's consecutive ticks at which robot i's w flipped sign."""
        ws = [d[i] for d in self.w]
        flips = sum(1 for a, b in zip(ws, ws[1:], strict=False)
                    if a * b < 0 and min(abs(a), abs(b)) >= FLIP_W_MIN)
        return flips / max(1, len(ws) - 1)


def slot_report(judged: set[int], leader: int, targets: dict[int, int | None],
                slot_err: dict[int, float]) -> tuple[dict[str, Any], list[str]]:
    """(summary.json `slots`, V problems): every judged follower at its slot or why not."""
    off: dict[str, float | None] = {}
    errors: dict[str, float | None] = {}
    problems = []
    for f in sorted(judged - {leader}):
        t = targets.get(f)
        if t is None:
            continue  # "follows nobody": already a V problem
        e = slot_err.get(f, math.nan)
        errors[str(f)] = round(e, 6) if math.isfinite(e) else None
        if t not in judged:
            problems.append(f"robot {f} follows robot {t}, which is not running")
            off[str(f)] = None if not math.isfinite(e) else round(e, 6)
        elif not e <= AT_SLOT_M:
            problems.append(f"robot {f} is {e:.2f} m from its slot" if math.isfinite(e)
                            else f"robot {f} has no slot")
            off[str(f)] = None if not math.isfinite(e) else round(e, 6)
    return {"tolerance_m": AT_SLOT_M, "off_slot": off, "errors_m": errors}, problems


def not_at_slot(judged: set[int], leader: int, slots: dict[str, Any]) -> set[int]:
    """The judged followers not at a slot: those off it, and those that follow nobody."""
    at = {int(i) for i, e in slots["errors_m"].items()} - {int(i) for i in slots["off_slot"]}
    return judged - {leader} - at


def stall_report(watch: StallWatch, judged: set[int], leader: int,
                 off_slot: set[int]) -> dict[str, Any]:
    """summary.json `stalled`: the ids, and per stalled robot what was seen."""
    robots: dict[str, dict[str, Any]] = {}
    for i in sorted(watch.served_throughout() & judged):
        moved, flips = watch.moved_m(i), watch.flip_share(i)
        still = i != leader and i in off_slot and moved <= STALL_RADIUS_M
        flipping = flips >= FLIP_SHARE
        if still or flipping:
            robots[str(i)] = {"still": still, "flipping": flipping,
                              "moved_m": round(moved, 6), "flip_share": round(flips, 3)}
    return {"ids": [int(i) for i in robots], "robots": robots,
            "window_s": round(watch.window * DT_S, 6), "radius_m": STALL_RADIUS_M,
            "flip_share": FLIP_SHARE}
