"""What a fault did to the swarm, from the broadcasts robots sent (docs/faults.md).

`LeaderTrace.record` takes, per tick, the poses, the outboxes of the robots that ran and the
partition groups; `fault_metrics` turns the trace, the run's swarm-mean error series and the
fault events into, per event: detection time, election time, recovery time, error before
and after. Pure: numpy and the standard library.

Definitions (ticks k >= the event's step S; "alive" = robots that sent an outbox at k):
- noticed: an alive robot broadcasts cand != -1 (it takes part in an election) or a lid
  different from the one it broadcast at S - 1 (its view of who leads changed);
- settled: in every connected component of the alive robots' hearing graph (within sensor
  range, not cut by a partition), exactly one robot broadcasts role "leader" and every robot
  of the component broadcasts that leader's id as lid;
- detection: the first tick something is noticed, for leadership events only (a crash or
  pause of a robot that led, a partition, a heal); other events report None;
- election: the first tick from which "settled" holds for ELECTION_STABLE_TICKS ticks in a row,
  before the next event, reported only for events that were noticed;
- recovery: the first tick from which the swarm-mean error (every alive follower tracking)
  stays below 0.1 m until the next event or the end of the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from world.metrics import CONVERGED_ERROR_M, TAIL_STEPS
from world.sensing import pairwise

ELECTION_STABLE_TICKS = 10  # 1 s: a settled leadership that holds, not a passing state
BEFORE_STEPS = TAIL_STEPS  # error before: mean over this many steps before the event


def components(poses: np.ndarray, alive: list[int], range_m: float,
               groups: np.ndarray | None = None) -> list[list[int]]:
    """Connected components (sorted lists of ids) of the alive robots' hearing graph."""
    if not alive:
        return []
    p = poses[alive]
    dist, _ = pairwise(p)
    adj = dist <= range_m
    if groups is not None:
        g = groups[alive]
        adj &= g[:, None] == g[None, :]
    seen = np.zeros(len(alive), dtype=bool)
    out = []
    for s in range(len(alive)):
        if seen[s]:
            continue
        comp, todo = [], [s]
        seen[s] = True
        while todo:
            a = todo.pop()
            comp.append(alive[a])
            new = np.flatnonzero(adj[a] & ~seen)
            seen[new] = True
            todo.extend(new.tolist())
        out.append(sorted(comp))
    return sorted(out)


def settled(comps: list[list[int]], bcs: dict[int, dict[str, Any]]) -> bool:
    """Exactly one leader per component, and every robot of it names that leader."""
    for comp in comps:
        leaders = [i for i in comp if bcs[i]["role"] == "leader"]
        if len(leaders) != 1 or any(bcs[i]["lid"] != leaders[0] for i in comp):
            return False
    return True


@dataclass
class LeaderTrace:
    """Per tick: who claimed to lead, each robot's lid and cand, and whether settled."""

    range_m: float
    leaders: list[list[int]] = field(default_factory=list)
    lid: list[dict[int, int]] = field(default_factory=list)
    cand: list[dict[int, int]] = field(default_factory=list)
    settled: list[bool] = field(default_factory=list)
    n_components: list[int] = field(default_factory=list)
    min_sep: list[float] = field(default_factory=list)

    def record(self, poses: np.ndarray, outs: dict[int, dict[str, Any]],
               groups: np.ndarray | None = None, min_sep: float = math.inf) -> None:
        self.min_sep.append(min_sep)
        bcs = {i: o["bc"] for i, o in outs.items()}
        alive = sorted(bcs)
        comps = components(poses, alive, self.range_m, groups)
        self.leaders.append([i for i in alive if bcs[i]["role"] == "leader"])
        self.lid.append({i: int(bcs[i]["lid"]) for i in alive})
        self.cand.append({i: int(bcs[i]["cand"]) for i in alive})
        self.settled.append(settled(comps, bcs))
        self.n_components.append(len(comps))

    def noticed_at(self, k: int, base: dict[int, int]) -> bool:
        if any(c != -1 for c in self.cand[k].values()):
            return True
        return any(i in base and base[i] != lid for i, lid in self.lid[k].items())

    def leader_changes(self) -> list[list[Any]]:
        """[[step, [leader ids]], ...] at every tick where the set of claimants changed."""
        out: list[list[Any]] = []
        for k, ls in enumerate(self.leaders):
            if not out or out[-1][1] != ls:
                out.append([k, ls])
        return out


def _first_stable(flags: list[bool], start: int, end: int, stable: int) -> int | None:
    run = 0
    for k in range(start, min(end, len(flags))):
        run = run + 1 if flags[k] else 0
        if run >= stable:
            return k - run + 1
    return None


def recovery_step(mean_err: list[float], start: int, end: int,
                  threshold: float = CONVERGED_ERROR_M) -> int | None:
    """First k in [start, end) from which mean_err stays < threshold up to end (NaN: not)."""
    last_bad = start - 1
    for k in range(start, min(end, len(mean_err))):
        if not mean_err[k] < threshold:
            last_bad = k
    nxt = last_bad + 1
    return nxt if nxt < min(end, len(mean_err)) else None


def _mean(xs: list[float]) -> float | None:
    vals = [x for x in xs if math.isfinite(x)]
    return float(np.mean(vals)) if vals else None


LEADERSHIP_KINDS = ("partition", "heal")


def leadership_event(ev: dict[str, Any], trace: LeaderTrace) -> bool:
    """Can this event cost (part of) the swarm its leader? A partition or heal, or a crash
    or pause of a robot that claimed to lead the tick before (or "leader" faults)."""
    if ev["kind"] in LEADERSHIP_KINDS:
        return True
    if ev["kind"] not in ("crash", "pause"):
        return False
    s = ev["step"]
    before = trace.leaders[s - 1] if 0 < s <= len(trace.leaders) else []
    return bool(ev["detail"].get("leader")) or bool(set(ev["ids"]) & set(before))


def fault_metrics(events: list[dict[str, Any]], trace: LeaderTrace, mean_err: list[float],
                  mean_tracked: list[float], dt_s: float) -> list[dict[str, Any]]:
    """One entry per event (summary.json `faults`); times in s of sim time, None if never."""
    steps = len(mean_err)
    starts = sorted({e["step"] for e in events})
    out = []
    for ev in events:
        s = ev["step"]
        nxt = next((t for t in starts if t > s), steps)
        base = trace.lid[s - 1] if 0 < s <= len(trace.lid) else {}
        lead = leadership_event(ev, trace)
        det = next((k for k in range(s, min(nxt, len(trace.lid)))
                    if trace.noticed_at(k, base)), None) if lead else None
        el = None if det is None else _first_stable(trace.settled, s, nxt, ELECTION_STABLE_TICKS)
        rec = recovery_step(mean_err, s, nxt)

        def secs(k: int | None, s: int = s) -> float | None:
            return None if k is None else round((k - s) * dt_s, 6)

        out.append({
            "step": s, "kind": ev["kind"], "ids": ev["ids"], "fault": ev.get("fault"),
            "leadership": lead,
            "detection_step": det, "detection_s": secs(det),
            "election_step": el, "election_s": secs(el),
            "recovery_step": rec, "recovery_s": secs(rec),
            "window_end_step": nxt,
            "error_before_m": _mean(mean_tracked[max(0, s - BEFORE_STEPS):s]),
            "error_after_m": _mean(mean_tracked[-TAIL_STEPS:]),
            "leaders_at_step": trace.leaders[s] if s < len(trace.leaders) else None,
            "leaders_at_end": trace.leaders[-1] if trace.leaders else None,
        })
    return out


def first_formed(mean_err: list[float], threshold: float = CONVERGED_ERROR_M) -> int | None:
    """First step at which the swarm-mean error is below threshold (formation formed)."""
    return next((k for k, e in enumerate(mean_err) if e < threshold), None)


def bodies(poses: np.ndarray, present: np.ndarray, state: dict[int, str],
           range_m: float) -> dict[str, dict[str, Any]]:
    """For each robot not running at the end: is its body there, and who senses it."""
    dist, _ = pairwise(poses)
    out = {}
    for i, st in sorted(state.items()):
        if st == "running":
            continue
        seen_by = [j for j in range(len(poses)) if j != i and present[i] and present[j]
                   and state.get(j) == "running" and dist[j, i] <= range_m]
        out[str(i)] = {"state": st, "present": bool(present[i]), "seen_by": seen_by}
    return out


def report(runner: Any, trace: LeaderTrace, log: Any, poses: np.ndarray, present: np.ndarray,
           dt_s: float) -> dict[str, Any]:
    """The fault sections of summary.json (docs/faults.md), the same for both engines."""
    formed = first_formed(log.mean_err)
    states = {i: str(st) for i, st in runner.state.items()}  # world.faults.RobotState names
    after = [x for x in trace.min_sep[formed:] if math.isfinite(x)] if formed is not None else []
    body = getattr(runner, "body", None)  # world.faults.BodyFaults: sensor and wheel faults
    return {
        **({} if body is None else {"body_faults": dict(body.counters)}),
        "fault_plan": runner.plan.describe(),
        "events": runner.events,
        "faults": fault_metrics(runner.events, trace, log.mean_err, log.mean_tracked, dt_s),
        "leaders_over_time": trace.leader_changes(),
        "first_formed_step": formed,
        "min_separation_after_formed_m": min(after) if after else None,
        "links": None if runner.links is None else dict(runner.links.counters),
        "robot_states": {str(i): st for i, st in states.items()},
        "bodies": bodies(poses, present, states, trace.range_m),
    }


def write_leaders_csv(path: Any, trace: LeaderTrace) -> None:
    """leaders.csv: step, leaders (count), ids (space-separated), settled, components."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "leaders", "ids", "settled", "components"])
        for k, ls in enumerate(trace.leaders):
            w.writerow([k, len(ls), " ".join(map(str, ls)), int(trace.settled[k]),
                        trace.n_components[k]])
