"""What a recording shows of a run, as plain arrays and lines (pure: no rerun).

`tick_frame` turns one tick -- ground-truth poses, the outboxes integrated, who was in whose
inbox, message counters -- into a `TickFrame`; `LeaderLog` turns frames into changes of
leader; `changes` picks the rows of a piecewise-constant series worth logging (the ends of
each run of equal rows, so a line plot still draws steps, not ramps); `fault_line`,
`MessageLog` and `end_lines` give the event log's lines with their levels: what went wrong
(a V that did not form and the robots left out, unexpected exits, late or invalid
messages) is WARN or ERROR and names the robots. world/recording.py sends all of it to
Rerun (docs/recording.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from world import metrics
from world.sensing import min_separation

LEADER, LEFT, RIGHT, STRAY, SILENT = range(5)  # what a robot is at a tick (map colours)
ROLE_NAMES = ("leader", "left wing", "right wing", "stray (follows nobody, or no wing)",
              "silent (no outbox: crashed, paused or late)")


@dataclass(frozen=True)
class TickFrame:
    """What the recording shows of one tick; arrays indexed by robot id (N rows)."""

    step: int
    poses: np.ndarray  # (N, 3) ground truth x m, y m, theta rad, before the tick's move
    role: np.ndarray  # (N,) LEADER, LEFT, RIGHT, STRAY or SILENT
    target: np.ndarray  # (N,) id followed, -1 none
    answered: np.ndarray  # (N,) bool: an outbox of this robot was integrated at this tick
    error: np.ndarray  # (N, 4) true e_x, e_y, e_theta, |e|; NaN when not tracking
    cmd: np.ndarray  # (N, 2) v m/s, w rad/s as sent
    gains: np.ndarray  # (N, 9) in use; NaN when none
    fitness: np.ndarray  # (N, 2) BSO best and mean fitness; NaN when none
    inbox: list[list[int]]  # per robot: the ids whose broadcast its inbox of this tick carried
    mean_error_m: float  # over the followers that track someone; NaN if none (swarm.csv)
    min_separation_m: float
    untracked: int
    messages: tuple[int, int, int]  # delivered, late, invalid during this tick
    ticks_per_s: float  # wall-clock rate of the last few ticks; NaN if unknown
    epoch: np.ndarray  # (N,) leadership epoch held or relayed by an answering robot, -1 else


def tick_frame(step: int, poses: np.ndarray, rows: np.ndarray, inbox: list[list[int]],
               l_d_m: float, messages: tuple[int, int, int], ticks_per_s: float = math.nan,
               present: np.ndarray | None = None) -> TickFrame:
    """The frame of tick `step`: poses before the move; `rows`, the outboxes integrated at
    it (wire.messages.outbox_rows: id, leader, side, target, v, w, 9 gains, fbest, fmean,
    epoch).

    True errors are scored exactly as world.runlog.RunLog scores them (eq. 5 on ground
    truth, for the target and wing each follower reports), so the recording agrees with
    summary.json and swarm.csv. A follower with no target or no wing is a STRAY, whatever
    side it last chose. Raises TypeError/ValueError/IndexError on malformed rows."""
    n = len(poses)
    role = np.full(n, SILENT, dtype=np.int64)
    target = np.full(n, -1, dtype=np.int64)
    answered = np.zeros(n, dtype=bool)
    error = np.full((n, 4), math.nan)
    cmd = np.full((n, 2), math.nan)
    gains = np.full((n, 9), math.nan)
    fitness = np.full((n, 2), math.nan)
    epoch = np.full(n, -1, dtype=np.int64)
    ids = rows[:, 0].astype(np.int64)
    answered[ids] = True
    epoch[ids] = rows[:, 17]
    cmd[ids], gains[ids], fitness[ids] = rows[:, 4:6], rows[:, 6:15], rows[:, 15:17]
    errs = []
    untracked = 0
    pl = np.asarray(poses).tolist()  # tuples of floats: ~3x faster to index than the array
    for i, leader, side, tgt in zip(ids.tolist(), rows[:, 1].tolist(), rows[:, 2].tolist(),
                                    rows[:, 3].astype(np.int64).tolist(), strict=True):
        if leader:
            role[i] = LEADER
            continue
        if 0 <= tgt < n:
            target[i] = tgt
        if 0 <= tgt < n and side != 0:
            role[i] = LEFT if side == 1 else RIGHT
            ex, ey, eth = metrics.true_error(pl, i, tgt, int(side), l_d_m)  # type: ignore[arg-type]
            error[i] = (ex, ey, eth, math.hypot(ex, ey))
            errs.append(math.hypot(ex, ey))
        else:
            role[i] = STRAY
            untracked += 1
    return TickFrame(step, np.asarray(poses, dtype=float), role, target, answered, error,
                     cmd, gains, fitness, inbox, float(np.mean(errs)) if errs else math.nan,
                     min_separation(poses, present), untracked, messages, ticks_per_s, epoch)


def changes(values: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    """Which rows of a piecewise-constant series (T, k) to log: the first and the last row
    of every run of equal rows (NaN equal to NaN), and the batch's last row (the next batch
    may change it). `prev` is the row logged last before this batch (None: nothing yet).
    Drawn as a line, the rows kept give exactly the plot of every row; read back and held
    forward (each step takes the last row logged at or before it), exactly every row."""
    t = len(values)
    if t == 0:
        return np.zeros(0, dtype=bool)
    v = values.reshape(t, -1)
    same = ((v[1:] == v[:-1]) | (np.isnan(v[1:]) & np.isnan(v[:-1]))).all(axis=1)
    keep = np.ones(t, dtype=bool)
    keep[1:] = ~same  # the first row of a run
    keep[:-1] |= ~same  # the last row of a run
    if prev is not None:
        p = prev.reshape(1, -1)
        keep[0] = not ((v[0] == p) | (np.isnan(v[0]) & np.isnan(p))).all()
        keep[0] |= t > 1 and not same[0]
    keep[-1] = True
    return keep


def gaps(values: np.ndarray, prev_gap: bool = False) -> np.ndarray:
    """Which rows of a series with gaps (rows all NaN: a robot tracking nobody) to log:
    every row with a number, and the first row of each gap (`prev_gap`: the row logged
    last before this batch was a gap). A line plot breaks at a NaN, so it draws the same;
    held forward, the rows kept give every row back."""
    t = len(values)
    gap = np.isnan(values.reshape(t, -1)).all(axis=1)
    before = np.concatenate([[prev_gap], gap[:-1]]) if t else gap
    return ~gap | ~before


LEADER_SILENT_TICKS = 5  # a leader missing from this many ticks' outboxes no longer leads
# (one late outbox in spawn must not log a change of leader)


class LeaderLog:
    """The `events` lines for changes of who leads (elections, split groups), from the
    frames alone: a robot leads while its outboxes say so; a silent one stops leading after
    LEADER_SILENT_TICKS ticks without an outbox (the line is then dated the step after its
    last one). Pure: `update` returns (text, level, step), if anything changed."""

    def __init__(self) -> None:
        self.last_seen: dict[int, int] = {}  # leader id -> step of its last leader outbox
        self.epoch: dict[int, int] = {}
        self.logged: tuple[tuple[int, int], ...] | None = None

    def leader(self) -> float:
        """The id of the robot leading (the lowest, if several claim it), NaN if none."""
        return float(min(self.last_seen)) if self.last_seen else math.nan

    def update(self, f: TickFrame) -> tuple[str, str, int] | None:
        step = f.step
        silent = [i for i, k in self.last_seen.items() if f.step - k >= LEADER_SILENT_TICKS]
        if silent:
            step = max(self.last_seen[i] for i in silent) + 1
        for i in [*silent, *(i for i in self.last_seen if f.answered[i])]:  # or stepped down
            self.last_seen.pop(i, None)
        lead = np.flatnonzero(f.role == LEADER).tolist()  # role LEADER: it answered
        for i in lead:
            self.last_seen[i], self.epoch[i] = f.step, int(f.epoch[i])
        now = tuple(sorted((i, self.epoch[i]) for i in self.last_seen))
        if now == self.logged:
            return None
        first, self.logged = self.logged is None, now
        if lead or not silent:
            step = f.step
        if not now:
            return "no robot leads", "WARN", step
        text = "; ".join(f"robot {i} leads, epoch {e}" for i, e in now)
        return text, "INFO" if len(now) == 1 or first else "WARN", step


MESSAGE_LINE_EVERY = 100  # steps: late or invalid outboxes get one line per this many steps


class MessageLog:
    """WARN lines for ticks with late or invalid outboxes (lockstep: a robot missed the
    tick; invalid: malformed or forged), naming the robots whose outbox was missing: the
    first such tick, then at most one line per MESSAGE_LINE_EVERY steps with the count
    since. Pure: `update` returns (text, level, step) or None."""

    def __init__(self) -> None:
        self.pending = [0, 0]  # late, invalid since the last line
        self.last_line: int | None = None

    def update(self, f: TickFrame) -> tuple[str, str, int] | None:
        late, invalid = f.messages[1], f.messages[2]
        if late <= 0 and invalid <= 0:
            return None
        self.pending[0] += late
        self.pending[1] += invalid
        if self.last_line is not None and f.step - self.last_line < MESSAGE_LINE_EVERY:
            return None
        since = "" if self.last_line is None else f" since step {self.last_line}"
        self.last_line = f.step
        missing = np.flatnonzero(~f.answered).tolist()
        who = f"; no outbox this tick from robots {ids_text(missing)}" if missing else ""
        parts = [f"{k} {what}" for k, what in ((self.pending[0], "late"),
                                               (self.pending[1], "invalid")) if k]
        self.pending = [0, 0]
        return f"messages: {', '.join(parts)} outboxes{since}{who}", "WARN", f.step


def ids_text(ids: list[int], most: int = 20) -> str:
    head = ", ".join(str(i) for i in ids[:most])
    return head + (f" and {len(ids) - most} more" if len(ids) > most else "")


def fault_line(ev: Any) -> tuple[str, int | None, str] | None:
    """(text, step, level) of a fault event (world.faults: {step, kind, ids, detail, fault}),
    None if `ev` is not one (a world status comes from the bus: anyone may write there)."""
    from world.faults import describe_event

    if not isinstance(ev, dict) or not isinstance(ev.get("kind"), str) \
            or not isinstance(ev.get("step"), int) or not isinstance(ev.get("ids"), list) \
            or not isinstance(ev.get("detail"), dict):
        return None
    calm = ev["kind"] in ("resume", "restart") or ev["kind"].endswith("_end")
    return describe_event(ev), ev["step"], "INFO" if calm else "WARN"


def end_line(summary: dict[str, Any]) -> str:
    """The `events` line that ends a run, from its summary."""
    err = summary.get("mean_error_m")
    sep = summary.get("min_separation_m")
    tps = (summary.get("timing") or {}).get("steps_per_s")
    word = "interrupted" if summary.get("interrupted") else "end"
    return (f"{word}: {summary.get('steps')} steps, mean error "
            f"{'-' if err is None else f'{err:.4f}'} m, convergence step "
            f"{summary.get('convergence_step')}, min separation "
            f"{'-' if sep is None else f'{sep:.3f}'} m, valid V {summary.get('valid_v')}"
            + ("" if tps is None else f", {tps:.0f} ticks/s"))


def end_level(summary: dict[str, Any]) -> str:
    """INFO for a run that ended as planned with a valid V; WARN otherwise; ERROR when a
    process died or the run failed."""
    if summary.get("unexpected_exits") or (summary.get("end") or {}).get("ok") is False:
        return "ERROR"
    bad = summary.get("interrupted") or summary.get("valid_v") is False
    return "WARN" if bad else "INFO"


def end_lines(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(text, level) lines that explain the end before the end line: why the V is not
    valid and which robots were left out, unexpected exits, late and invalid messages."""
    out: list[tuple[str, str]] = []
    problems = [str(p) for p in summary.get("v_problems") or []]
    if summary.get("valid_v") is False:
        stray = sorted(int(p.split()[1]) for p in problems
                       if p.startswith("robot ") and p.endswith("follows nobody")
                       and p.split()[1].isdigit())
        if stray:
            out.append((f"V not formed: {len(stray)} robots left out (follow nobody): "
                        f"{ids_text(stray, 60)}", "WARN"))
        other = [p for p in problems if not p.endswith("follows nobody")]
        if other or not stray:
            out.append(("V not formed: " + ("; ".join(other[:10]) or "no reason given")
                        + (f" and {len(other) - 10} more" if len(other) > 10 else ""),
                        "WARN"))
    for msg in summary.get("unexpected_exits") or []:
        out.append((f"unexpected exit: {msg}", "ERROR"))
    m = summary.get("messages") or {}
    bad = {k: m.get(k) for k in ("late", "invalid", "duplicate", "missed", "late_ticks")
           if isinstance(m.get(k), int) and m.get(k)}
    if bad:
        reasons = m.get("invalid_reasons") or {}
        out.append(("messages over the run: " + ", ".join(f"{k} {v}" for k, v in bad.items())
                    + (f" (invalid: {reasons})" if reasons else ""), "WARN"))
    end = summary.get("end") or {}
    if end.get("ok") is False:
        out.append((f"run failed: {end.get('reason')}", "ERROR"))
    return out
