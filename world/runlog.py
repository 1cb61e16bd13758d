"""What a run leaves behind: per-step CSVs and summary.json (docs/outputs.md).

`RunLog.record` takes the ground-truth poses of tick k and the outboxes robots sent at k;
it scores true errors (world.metrics) and keeps the series the summary needs. A formation
run is scored as a V (world.metrics); a flocking run (behaviour "flocking", read from the
summary's base) by its own numbers (world.flockmetrics), the V ones being n/a (null).

The CSVs are written a tick at a time: each file gets one unbuffered write of whole lines
per tick, so a world killed mid-run leaves whole rows up to its last tick (`salvage` reads
them back).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import IO, Any

import numpy as np

from world import metrics, stallmetrics
from world.flockmetrics import FlockSeries
from world.sensing import min_separation

GAIN_COLS = [f"g{i}" for i in range(9)]
ROBOTS_HEADER = ["step", "id", "target", "side", "ex", "ey", "eth", "err", "v", "w",
                 *GAIN_COLS, "fbest", "fmean"]
SWARM_HEADER = ["step", "mean_err", "untracked", "min_sep"]
POSES_HEADER = ["step", "id", "x", "y", "theta"]
CSV_NAMES = ("robots.csv", "swarm.csv", "poses.csv")


class RunLog:
    def __init__(self, out_dir: Path | None, n: int, leader: int, l_d: float,
                 behaviour: str | None = None) -> None:
        """`behaviour` ("formation" or "flocking"): a formation log skips the flocking
        series (~50 us a tick at N = 21); None, not known yet, keeps them."""
        self.n = n
        self.leader_initial = leader
        self.leader = leader
        self.l_d = l_d
        self.mean_err: list[float] = []  # NaN while any follower tracks nobody
        self.mean_tracked: list[float] = []  # over the followers that track someone
        self.untracked: list[int] = []
        self.min_sep = math.inf
        self.targets: dict[int, int | None] = {}
        self.sides: dict[int, int] = {}
        self.heard: dict[int, int] = {}  # robot id -> last step it had an outbox scored
        self.flock = FlockSeries() if behaviour != "formation" else None
        self.slot_err: dict[int, float] = {}  # follower -> true slot error at its last tick
        self.stall = stallmetrics.StallWatch()
        self.final_present: np.ndarray | None = None
        self.out_dir = out_dir
        self._files: dict[str, IO[bytes]] = {}
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            for name, header in zip(CSV_NAMES, (ROBOTS_HEADER, SWARM_HEADER, POSES_HEADER),
                                    strict=True):
                self._files[name] = open(out_dir / name, "wb", buffering=0)  # noqa: SIM115
                _write_rows(self._files[name], [header])

    def record(self, step: int, poses: np.ndarray, outs: dict[int, dict[str, Any]],
               present: np.ndarray | None = None) -> float:
        """Score tick `step`; returns the swarm-mean true error (m; NaN if nobody tracks)."""
        sep = min_separation(poses, present)
        self.last_sep = sep
        self.min_sep = min(self.min_sep, sep)
        if self.flock is not None:
            self.flock.add(poses, present)
        self.stall.record(poses, outs)
        errs = []
        untracked = 0
        rows = []
        for i, out in sorted(outs.items()):
            self.heard[i] = step
            bc, tel = out["bc"], out["tel"]
            if bc["role"] == "leader":
                self.leader = i
                continue
            tgt = bc["target"] if bc["target"] >= 0 else None
            self.targets[i], self.sides[i] = tgt, bc["side"]
            e = (math.nan,) * 3
            if tgt is not None and tgt < self.n and bc["side"] != 0:
                e = metrics.true_error(poses, i, tgt, bc["side"], self.l_d)
                errs.append(math.hypot(e[0], e[1]))
                self.slot_err[i] = errs[-1]
            else:
                untracked += 1
                self.slot_err[i] = math.nan
            if self._files:
                rows.append(_robot_row(step, i, tgt, bc["side"], e, out, tel))
        mean = float(np.mean(errs)) if errs else math.nan
        self.mean_err.append(mean if untracked == 0 else math.nan)
        self.mean_tracked.append(mean)
        self.untracked.append(untracked)
        if self._files:
            self._write_tick(step, rows, [step, f"{mean:.6g}", untracked, f"{sep:.6g}"], poses)
        return mean

    def _write_tick(self, step: int, robot_rows: list[list[Any]], swarm_row: list[Any],
                    poses: np.ndarray) -> None:
        """One write of whole lines per file (robots, swarm, poses, in that order)."""
        _write_rows(self._files["robots.csv"], robot_rows)
        _write_rows(self._files["swarm.csv"], [swarm_row])
        _write_rows(self._files["poses.csv"],
                    ([step, i, f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.4f}"]
                     for i, p in enumerate(poses.tolist())))

    def close_series(self, final_poses: np.ndarray, present: np.ndarray | None = None) -> None:
        self.min_sep = min(self.min_sep, min_separation(final_poses, present))
        self.final_present = present
        for f in self._files.values():
            f.close()
        self._files = {}

    def summary(self, base: dict[str, Any], final_poses: np.ndarray,
                timing: dict[str, float], alive: set[int] | None = None) -> dict[str, Any]:
        """`alive`: the robots still running (faults); the V is judged over them only, less
        those silent at the end (metrics.judged_robots: a robot killed from outside)."""
        flocking = base.get("behaviour") == "flocking"
        out = {**base, **(self._flock_summary(final_poses) if flocking else
                          self._v_summary(alive))}
        out.update({
            "final_targets": {str(k): v for k, v in sorted(self.targets.items())},
            "final_sides": {str(k): v for k, v in sorted(self.sides.items())},
            "final_poses": {str(i): [float(x) for x in p] for i, p in enumerate(final_poses)},
            "leader_id_initial": self.leader_initial,
            "leader_id_final": self.leader,
            "timing": timing,
        })
        return out

    def _v_summary(self, alive: set[int] | None) -> dict[str, Any]:
        """The formation (V) scores, in the order summary.json has always had them."""
        last = len(self.untracked) - 1
        judged = metrics.judged_robots(self.heard, last, alive, self.leader)
        problems = metrics.v_problems(self.leader, self.targets, self.sides, judged)
        slots, off = stallmetrics.slot_report(judged, self.leader, self.targets, self.slot_err)
        stalled = stallmetrics.stall_report(self.stall, judged, self.leader,
                                            stallmetrics.not_at_slot(judged, self.leader, slots))
        return {
            "mean_error_m": metrics.tail_mean(self.mean_tracked),
            "convergence_step": metrics.convergence_step(self.mean_err),
            "min_separation_m": self._min_sep(),
            "final_untracked": self.untracked[-1] if self.untracked else None,
            "valid_v": not problems and not off,
            "v_problems": problems,
            "slot_problems": off,
            "slots": slots,
            "stalled": stalled,
        }

    def _flock_summary(self, final_poses: np.ndarray) -> dict[str, Any]:
        """A flocking run: the V scores are n/a (null), the flock's are under "flocking"."""
        return {
            "mean_error_m": None, "convergence_step": None,
            "min_separation_m": self._min_sep(), "final_untracked": None,
            "valid_v": None, "v_problems": [],
            "flocking": (self.flock or FlockSeries()).summary(final_poses, self.final_present,
                                                              self.min_sep),
        }

    def _min_sep(self) -> float | None:
        return self.min_sep if math.isfinite(self.min_sep) else None


def _robot_row(step: int, i: int, tgt: int | None, side: int, e: tuple[float, float, float],
               out: dict[str, Any], tel: dict[str, Any]) -> list[Any]:
    g = tel["gains"] or [math.nan] * 9
    return [step, i, -1 if tgt is None else tgt, side, *(f"{x:.6g}" for x in e),
            f"{math.hypot(e[0], e[1]):.6g}", f"{out['cmd'][0]:.6g}", f"{out['cmd'][1]:.6g}",
            *(f"{x:.6g}" for x in g), _fmt(tel["fbest"]), _fmt(tel["fmean"])]


def _write_rows(f: IO[bytes], rows: Any) -> None:
    """Format rows as CSV lines (the csv module's default dialect) and write them at once."""
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    data = buf.getvalue().encode()
    view = memoryview(data)
    while view:  # an unbuffered file: a short write is possible in principle, not a cut row
        n = f.write(view)
        view = view[n or 0:]


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.6g}"


def salvage(out_dir: Path) -> dict[str, Any]:
    """What the CSVs of a run whose world died can still say (docs/outputs.md).

    Trims a cut last line off each CSV of `out_dir` (in place; whole rows are kept), then
    reads swarm.csv: "steps" (whole swarm.csv rows, one per scored tick), "last_step", the
    last step's "last_mean_error_m" (m, over the followers tracking someone; None if nobody
    did) and "last_untracked", "min_separation_m" over the rows, and "mean_error_m" and
    "convergence_step" computed as in a summary (world.metrics) but from the CSV's
    6-significant-digit values and over the recorded steps only. "trimmed_bytes" says what
    was cut per file. A run that never started gives {"steps": 0}.
    """
    trimmed = {name: _trim_cut_line(out_dir / name) for name in CSV_NAMES
               if (out_dir / name).exists()}
    rows = _swarm_rows(out_dir / "swarm.csv")
    out: dict[str, Any] = {"salvaged": True, "steps": len(rows), "trimmed_bytes": trimmed}
    if not rows:
        return out
    tracked = [float(r["mean_err"]) for r in rows]
    untracked = [int(r["untracked"]) for r in rows]
    seps = [float(r["min_sep"]) for r in rows if math.isfinite(float(r["min_sep"]))]
    last = tracked[-1]
    out.update({
        "last_step": int(rows[-1]["step"]),
        "last_mean_error_m": last if math.isfinite(last) else None,
        "last_untracked": untracked[-1],
        "min_separation_m": min(seps) if seps else None,
        "mean_error_m": metrics.tail_mean(tracked),
        "convergence_step": metrics.convergence_step(
            [e if u == 0 else math.nan for e, u in zip(tracked, untracked, strict=True)]),
    })
    return out


def _trim_cut_line(path: Path) -> int:
    """Cut `path` back to its last newline (a row the writer did not finish); bytes cut."""
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    if keep < len(data):
        with open(path, "r+b") as f:
            f.truncate(keep)
    return len(data) - keep


def _swarm_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path
