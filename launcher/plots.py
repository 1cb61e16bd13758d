"""Figures of the experiments (matplotlib, Agg backend; imported only when plotting).

Each figure is drawn from files a run or an experiment wrote (docs/outputs.md): the full
outputs of one kept run (poses.csv, robots.csv, summary.json) for the paper's per-robot
figures, and the experiment's rows and table for the statistics.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

GAINS = ("k_xp", "k_xi", "k_xd", "k_yp", "k_yi", "k_yd", "k_θp", "k_θi", "k_θd")
SIDE_COLOURS = {1: "tab:blue", -1: "tab:red", 0: "grey"}
DPI = 64  # keeps every PNG under 300 KB (Fig. 11 at N = 51 is the largest, ~230 KB)
CONTROLLER_COLOURS = {"bso": "tab:blue", "pso": "tab:orange", "random": "tab:green",
                      "best-fixed": "tab:purple", "naive-fixed": "tab:grey",
                      "robust bso": "tab:red", "robust fixed": "tab:brown"}  # BASELINE_VARIANTS


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class RunData:
    """One run's outputs, read back: trajectories, per-follower errors and gains."""

    def __init__(self, run_dir: Path) -> None:
        self.summary = json.loads((run_dir / "summary.json").read_text())
        self.dt = float(self.summary["dt_s"])
        self.traj: dict[int, list[tuple[float, float]]] = defaultdict(list)
        with open(run_dir / "poses.csv") as f:
            for r in csv.DictReader(f):
                self.traj[int(r["id"])].append((float(r["x"]), float(r["y"])))
        steps = int(self.summary["steps"])
        self.t = np.arange(steps) * self.dt
        # per follower, every step (NaN while it tracks nobody, so lines break there)
        self.err: dict[int, np.ndarray] = {}  # (steps, 4): e_x, e_y, e_theta, |(e_x, e_y)|
        self.gains: dict[int, np.ndarray] = {}  # (steps, 9)
        with open(run_dir / "robots.csv") as f:
            for r in csv.DictReader(f):
                i, k = int(r["id"]), int(r["step"])
                if i not in self.err:
                    self.err[i] = np.full((steps, 4), np.nan)
                    self.gains[i] = np.full((steps, 9), np.nan)
                self.err[i][k] = [float(r[c] or "nan") for c in ("ex", "ey", "eth", "err")]
                self.gains[i][k] = [float(r[f"g{j}"] or "nan") for j in range(9)]

    def title(self) -> str:
        s = self.summary
        return f"N = {s['n_robots']}, seed {s['seed']}, {s['route']} route, {s['tuning']}"


def trajectories(run: RunData, path: Path, caption: str) -> None:
    """Paths of every robot (dot: start) and the final formation with who follows whom."""
    plt = _plt()
    s = run.summary
    final = {int(k): v for k, v in s["final_poses"].items()}
    sides = {int(k): v for k, v in s.get("final_sides", {}).items()}
    leader = s["leader_id_final"]
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    for i, pts in run.traj.items():
        xs, ys = np.asarray(pts).T
        c = "black" if i == leader else SIDE_COLOURS[sides.get(i, 0)]
        ax.plot(xs, ys, lw=0.6, color=c, alpha=0.55)
        ax.plot(xs[0], ys[0], "o", ms=3, color=c)
    for i, p in final.items():
        c = "black" if i == leader else SIDE_COLOURS[sides.get(i, 0)]
        ax.arrow(p[0], p[1], 0.4 * math.cos(p[2]), 0.4 * math.sin(p[2]), head_width=0.2,
                 color=c, length_includes_head=True)
    for f, t in s.get("final_targets", {}).items():
        if t is not None:
            a, b = final[int(f)], final[t]
            ax.plot([a[0], b[0]], [a[1], b[1]], ":", color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_title(f"{caption}: {run.title()}\nblack: leader, blue: left wing, red: right "
                 "wing; dotted: who follows whom", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    _save(fig, path)


def gains(run: RunData, path: Path, caption: str) -> None:
    """The 9 gains in use of every follower over time, one panel per gain."""
    plt = _plt()
    fig, axes = plt.subplots(3, 3, figsize=(11, 7.5), sharex=True)
    for j, ax in enumerate(axes.flat):
        for _, g in sorted(run.gains.items()):
            ax.plot(run.t, g[:, j], lw=0.6)
        ax.set_title(GAINS[j], fontsize=9)
        if j >= 6:
            ax.set_xlabel("time (s)")
    fig.suptitle(f"{caption}: {run.title()}; one line per follower (gaps: not tracking)",
                 fontsize=10)
    _save(fig, path)


def errors(run: RunData, path: Path, caption: str) -> None:
    """Ground-truth tracking errors e_x, e_y, e_theta and |(e_x, e_y)| of every follower."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    names = ("e_x (m)", "e_y (m)", "e_θ (rad)", "|(e_x, e_y)| (m), log scale")
    for j, ax in enumerate(axes.flat):
        for _, e in sorted(run.err.items()):
            ax.plot(run.t, e[:, j], lw=0.5)
        ax.set_title(names[j], fontsize=9)
        if j == 3:
            ax.set_yscale("log")
            ax.set_ylim(1e-4, 20.0)
            ax.axhline(0.1, ls="--", color="k", lw=0.8)
        else:
            ax.set_ylim(-1.0, 1.0)
        if j >= 2:
            ax.set_xlabel("time (s)")
    s = run.summary
    conv = s["convergence_step"]
    fig.suptitle(f"{caption}: {run.title()}; mean error of the last 10 s "
                 f"{_num(s['mean_error_m'], '.4f')} m, convergence "
                 f"{'never' if conv is None else f'at {conv * run.dt:.1f} s'}", fontsize=10)
    _save(fig, path)


def swarm_series(rows: list[dict[str, Any]], path: Path, caption: str,
                 median: bool = False) -> None:
    """Swarm-mean error over time per N: every run, or (`median`) the median over seeds."""
    plt = _plt()
    from launcher.experiments import DT_S, SERIES_EVERY_STEPS

    fig, ax = plt.subplots(figsize=(9, 4.5))
    sizes = sorted({r["n"] for r in rows})
    cmap = plt.get_cmap("viridis", max(len(sizes), 2))
    for j, n in enumerate(sizes):
        rs = [r for r in rows if r["n"] == n]
        if median:
            m = min(len(r["series"]) for r in rs)
            lines = [_nanmedian(np.asarray([r["series"][:m] for r in rs], float))]
        else:
            lines = [np.asarray(r["series"], float) for r in rs]
        for k, y in enumerate(lines):
            t = np.arange(len(y)) * SERIES_EVERY_STEPS * DT_S
            ax.plot(t, y, lw=0.9 if median else 0.6, alpha=0.9 if median else 0.6,
                    color=cmap(j), label=f"N = {n}" if k == 0 else None)
    ax.set_yscale("log")
    ax.axhline(0.1, ls="--", color="k", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("swarm-mean error (m)" + (", median over seeds" if median else ""))
    ax.set_title(caption, fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def median_series(rows: list[dict[str, Any]], path: Path, caption: str) -> None:
    swarm_series(rows, path, caption, median=True)


def scalability(table: list[dict[str, Any]], path: Path, caption: str) -> None:
    """Fig. 10: error after convergence and convergence time (mean ± sd) against N."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    by_engine: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for t in table:
        by_engine[t["engine"]].append(t)
    width = 0.8 / max(len(by_engine), 1)
    for e, (engine, ts) in enumerate(sorted(by_engine.items())):
        ts = sorted(ts, key=lambda t: t["n"])
        x = np.arange(len(ts)) + (e - (len(by_engine) - 1) / 2) * width
        for ax, m, sd in ((axes[0], "error_m", "error_sd_m"), (axes[1], "conv_s", "conv_sd_s")):
            vals = [t[m] if t[m] is not None else 0.0 for t in ts]
            sds = [t[sd] if t[sd] is not None else 0.0 for t in ts]
            ax.bar(x, vals, width, yerr=sds, capsize=2, label=engine)
            for xi, t, v in zip(x, ts, vals, strict=True):
                ax.annotate(f"{t['converged']}/{t['runs']}", (xi, v), ha="center",
                            va="bottom", fontsize=6)
        for ax in axes:
            ax.set_xticks(np.arange(len(ts)), [str(t["n"]) for t in ts])
    axes[0].set_ylabel("mean error after convergence (m)")
    axes[1].set_ylabel("convergence time (s)")
    for ax in axes:
        ax.set_xlabel("N (robots, leader included); label: runs converged")
        ax.legend(fontsize=8)
    fig.suptitle(caption, fontsize=10)
    _save(fig, path)


def baselines(table: list[dict[str, Any]], path: Path, caption: str) -> None:
    """Converged runs, error after convergence and convergence time per controller."""
    plt = _plt()
    from launcher.experiments import BASELINE_VARIANTS, variant_label, variant_of

    cases = sorted({(t["scenario"], t["n"]) for t in table})
    ctrls = [c for c in BASELINE_VARIANTS if any(variant_of(t) == c for t in table)]
    cell = {(t["scenario"], t["n"], variant_of(t)): t for t in table}
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    width = 0.8 / len(ctrls)
    x = np.arange(len(cases))
    metrics = (("converged", "runs converged (fraction)"),
               ("error_m", "error after convergence (m)"),
               ("conv_s", "convergence time (s)"))
    for ax, (m, label) in zip(axes, metrics, strict=True):
        for j, c in enumerate(ctrls):
            ts = [cell.get((sc, n, c)) for sc, n in cases]
            if m == "converged":
                vals = [t["converged"] / t["runs"] if t else 0.0 for t in ts]
            else:
                vals = [(t[m] or 0.0) if t else 0.0 for t in ts]
            ax.bar(x + (j - (len(ctrls) - 1) / 2) * width, vals, width,
                   color=CONTROLLER_COLOURS[c], label=_control_label(c, variant_label(c)))
        ax.set_xticks(x, [f"{_short(sc)}\nN={n}" for sc, n in cases], fontsize=8)
        ax.set_ylabel(label)
    axes[0].set_ylim(0.0, 1.7)  # room for the legend above the bars
    axes[0].legend(fontsize=7, loc="upper center", ncol=2)
    fig.suptitle(caption, fontsize=10)
    _save(fig, path)


def _control_label(variant: str, label: str) -> str:
    """A legend entry: the robust rows say so (the paper's keep their labels)."""
    return f"robust: {label}" if variant.startswith("robust") else label


def _short(scenario: str) -> str:
    """"U-turn (route turns ...)" -> "U-turn", "robots removed (...)" -> "removed"."""
    return scenario.split(" (")[0].replace("robots ", "").replace("sensor ", "")


def controller_series(rows: list[dict[str, Any]], path: Path, caption: str) -> None:
    """Median (over seeds) swarm-mean error over time per controller, one panel per case,
    at most 4 panels a row."""
    plt = _plt()
    from launcher.experiments import (
        BASELINE_VARIANTS,
        DT_S,
        SERIES_EVERY_STEPS,
        variant_label,
        variant_of,
    )

    cases = sorted({(r["scenario"], r["n"]) for r in rows})
    cols = min(4, len(cases))
    nrows = -(-len(cases) // cols)
    fig, grid = plt.subplots(nrows, cols, figsize=(4.5 * cols, 3.6 * nrows), squeeze=False)
    axes = grid.ravel()
    for ax in axes[len(cases):]:
        ax.set_visible(False)
    for ax, (sc, n) in zip(axes, cases, strict=False):
        for c in BASELINE_VARIANTS:
            rs = [r for r in rows if r["scenario"] == sc and r["n"] == n and variant_of(r) == c]
            if not rs:
                continue
            m = min(len(r["series"]) for r in rs)
            a = np.asarray([r["series"][:m] for r in rs], dtype=float)
            med = _nanmedian(a)
            t = np.arange(m) * SERIES_EVERY_STEPS * DT_S
            ax.plot(t, med, lw=0.9, color=CONTROLLER_COLOURS[c],
                    label=_control_label(c, variant_label(c)))
        ax.set_yscale("log")
        ax.axhline(0.1, ls="--", color="k", lw=0.8)
        ax.set_title(f"{_short(sc)}, N = {n}", fontsize=9)
        ax.set_xlabel("time (s)")
    for row in grid:
        row[0].set_ylabel("swarm-mean error,\nmedian over seeds (m)")
    axes[0].legend(fontsize=7)
    fig.suptitle(caption, fontsize=10)
    _save(fig, path)


def experiment_figures(name: str, out: Path, rows: list[dict[str, Any]],
                       table: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """Draw the experiment's figures into `out`; returns (file name, caption) pairs."""
    figs: list[tuple[str, str]] = []

    def add(fname: str, caption: str, draw: Any, *args: Any) -> None:
        draw(*args, out / fname, caption)
        figs.append((fname, caption))

    kept = [r for r in rows if r["run_dir"]]
    if name in ("formation", "uturn"):
        first = ("Fig. 4", "Fig. 5", "Fig. 6") if name == "formation" else \
            ("Figs. 7a-b", "Fig. 8", "Fig. 9")
        if kept:
            run = RunData(Path(kept[0]["run_dir"]))
            add(f"{name}_trajectories.png", f"{first[0]}: trajectories and final formation",
                trajectories, run)
            add(f"{name}_gains.png", f"{first[1]}: gains of every follower", gains, run)
            add(f"{name}_errors.png", f"{first[2]}: tracking errors of every follower",
                errors, run)
        add(f"{name}_seeds.png", "swarm-mean error of every seed", swarm_series, rows)
    elif name == "scalability":
        add("scalability.png", "Fig. 10: scalability (mean ± sd over converged runs)",
            scalability, table)
        if kept:
            run = RunData(Path(kept[0]["run_dir"]))
            n = run.summary["n_robots"]
            add(f"scalability_errors_n{n}.png", f"Fig. 11: errors with {n - 1} followers",
                errors, run)
        add("scalability_series.png", "swarm-mean error over time, median over seeds, by N",
            median_series, rows)
    else:
        add("baselines.png", "baselines: the same scenarios under each controller",
            baselines, table)
        add("baselines_series.png", "swarm-mean error over time per controller",
            controller_series, rows)
    return figs


def _nanmedian(a: np.ndarray) -> np.ndarray:
    """Median over runs (axis 0) of the finite values; NaN where no run has one."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: nobody tracking
        return np.nanmedian(np.where(np.isfinite(a), a, np.nan), axis=0)


def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)
