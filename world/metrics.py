"""Ground-truth scoring of a run: true tracking errors, separation, V validity, summaries.

The world knows the true poses, so the errors reported here are eq. (3)-(5) evaluated on
ground truth for the target each robot says it follows, not the robots' own estimates.
"""

from __future__ import annotations

import math

import numpy as np

from model.geometry import LEFT, RIGHT, desired_pose, follower_frame_error, phi_d_for_side

CONVERGED_ERROR_M = 0.1  # swarm-mean error below which the swarm counts as converged
TAIL_STEPS = 100  # mean_error_m averages the last this many steps
GONE_TICKS = 10  # a robot with no outbox scored in the last this many ticks is gone (killed
# from outside): more than the real-time mode's window for a late command (world.node's
# TICK_WINDOW, 10 ticks), so a late or once-lost outbox does not count a robot as gone


def true_error(poses: np.ndarray, follower: int, target: int, side: int,
               l_d: float) -> tuple[float, float, float]:
    """Eq. (5) on ground truth for `follower` tracking its slot behind `target`."""
    des = desired_pose(tuple(poses[target]), l_d, phi_d_for_side(side))  # type: ignore[arg-type]
    return follower_frame_error(des, tuple(poses[follower]))  # type: ignore[arg-type]


def v_problems(leader: int, targets: dict[int, int | None], sides: dict[int, int],
               alive: set[int] | None = None) -> list[str]:
    """Why the follow graph is not a valid V (empty list: it is one).

    Valid: every follower has exactly one target, on a wing (LEFT/RIGHT); the target is the
    leader or a robot of the same wing; no target has two followers on one wing; following
    targets from any follower reaches the leader (no cycles).
    """
    alive = set(targets) | {leader} if alive is None else alive
    problems = []
    claims: dict[tuple[int, int], int] = {}
    for f, t in sorted(targets.items()):
        if f == leader or f not in alive:
            continue
        side = sides.get(f, 0)
        if t is None:
            problems.append(f"robot {f} follows nobody")
            continue
        if side not in (LEFT, RIGHT):
            problems.append(f"robot {f} has no wing")
        if t != leader and sides.get(t) != side:
            problems.append(f"robot {f} follows {t} of another wing")
        if (t, side) in claims:
            problems.append(f"robot {t} has two followers on wing {side}: {claims[(t, side)]}, {f}")
        claims[(t, side)] = f
    for f in sorted(targets):
        if f == leader or f not in alive:
            continue
        seen = {f}
        cur: int | None = f
        while cur is not None and cur != leader:
            cur = targets.get(cur)
            if cur is None:
                break
            if cur in seen:
                problems.append(f"robot {f} is on a follow cycle")
                break
            seen.add(cur)
    return problems


def judged_robots(heard: dict[int, int], last_step: int, alive: set[int] | None,
                  leader: int, gone_ticks: int = GONE_TICKS) -> set[int]:
    """The robots the final V is judged over: those in `alive` (all, if None) that had an
    outbox scored (`heard`: id -> last step) within `gone_ticks` of `last_step`, and the leader.

    Without it a robot killed from outside (not a planned fault, so still in `alive`) kept
    its last target in the V while the last tick's untracked count no longer saw it.
    """
    recent = {i for i, k in heard.items() if k > last_step - gone_ticks}
    return (recent if alive is None else recent & alive) | {leader}


def convergence_step(series: list[float], threshold: float = CONVERGED_ERROR_M) -> int | None:
    """First step after which the swarm-mean error stays below threshold (NaN: not)."""
    last_bad = -1
    for k, e in enumerate(series):
        if not (e < threshold):  # NaN counts as not converged
            last_bad = k
    nxt = last_bad + 1
    return nxt if nxt < len(series) else None


def tail_mean(series: list[float], tail: int = TAIL_STEPS) -> float | None:
    vals = [e for e in series[-tail:] if math.isfinite(e)]
    return float(np.mean(vals)) if vals else None
