"""What a run leaves behind: per-step CSVs and summary.json (docs/outputs.md).

`RunLog.record` takes the ground-truth poses of tick k and the outboxes robots sent at k;
it scores true errors (world.metrics) and keeps the series the summary needs.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from world import metrics
from world.sensing import min_separation

GAIN_COLS = [f"g{i}" for i in range(9)]


class RunLog:
    def __init__(self, out_dir: Path | None, n: int, leader: int, l_d: float) -> None:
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
        self.out_dir = out_dir
        self._robots_f = self._swarm_f = self._poses_f = None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            self._robots_f = open(out_dir / "robots.csv", "w", newline="")  # noqa: SIM115
            self._swarm_f = open(out_dir / "swarm.csv", "w", newline="")  # noqa: SIM115
            self._robots = csv.writer(self._robots_f)
            self._swarm = csv.writer(self._swarm_f)
            self._poses_f = open(out_dir / "poses.csv", "w", newline="")  # noqa: SIM115
            self._poses = csv.writer(self._poses_f)
            self._poses.writerow(["step", "id", "x", "y", "theta"])
            self._robots.writerow(["step", "id", "target", "side", "ex", "ey", "eth", "err",
                                   "v", "w", *GAIN_COLS, "fbest", "fmean"])
            self._swarm.writerow(["step", "mean_err", "untracked", "min_sep"])

    def record(self, step: int, poses: np.ndarray, outs: dict[int, dict[str, Any]],
               present: np.ndarray | None = None) -> float:
        """Score tick `step`; returns the swarm-mean true error (NaN if nobody tracks)."""
        sep = min_separation(poses, present)
        self.last_sep = sep
        self.min_sep = min(self.min_sep, sep)
        errs = []
        untracked = 0
        for i, out in sorted(outs.items()):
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
            else:
                untracked += 1
            if self._robots_f is not None:
                g = tel["gains"] or [math.nan] * 9
                self._robots.writerow([step, i, -1 if tgt is None else tgt, bc["side"],
                                       *(f"{x:.6g}" for x in e),
                                       f"{math.hypot(e[0], e[1]):.6g}",
                                       f"{out['cmd'][0]:.6g}", f"{out['cmd'][1]:.6g}",
                                       *(f"{x:.6g}" for x in g),
                                       _fmt(tel["fbest"]), _fmt(tel["fmean"])])
        mean = float(np.mean(errs)) if errs else math.nan
        self.mean_err.append(mean if untracked == 0 else math.nan)
        self.mean_tracked.append(mean)
        self.untracked.append(untracked)
        if self._swarm_f is not None:
            self._swarm.writerow([step, f"{mean:.6g}", untracked, f"{sep:.6g}"])
            self._poses.writerows([step, i, f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.4f}"]
                                  for i, p in enumerate(poses.tolist()))
        return mean

    def close_series(self, final_poses: np.ndarray, present: np.ndarray | None = None) -> None:
        self.min_sep = min(self.min_sep, min_separation(final_poses, present))
        for f in (self._robots_f, self._swarm_f, self._poses_f):
            if f is not None:
                f.close()

    def summary(self, base: dict[str, Any], final_poses: np.ndarray,
                timing: dict[str, float], alive: set[int] | None = None) -> dict[str, Any]:
        """`alive`: the robots still running (faults); the V is judged over them only."""
        problems = metrics.v_problems(self.leader, self.targets, self.sides, alive)
        return {
            **base,
            "mean_error_m": metrics.tail_mean(self.mean_tracked),
            "convergence_step": metrics.convergence_step(self.mean_err),
            "min_separation_m": self.min_sep if math.isfinite(self.min_sep) else None,
            "final_untracked": self.untracked[-1] if self.untracked else None,
            "valid_v": not problems,
            "v_problems": problems,
            "final_targets": {str(k): v for k, v in sorted(self.targets.items())},
            "final_sides": {str(k): v for k, v in sorted(self.sides.items())},
            "final_poses": {str(i): [float(x) for x in p] for i, p in enumerate(final_poses)},
            "leader_id_initial": self.leader_initial,
            "leader_id_final": self.leader,
            "timing": timing,
        }


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.6g}"


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path
