"""A prepared set of fault runs: a table and plots of error vs time with the faults marked.

    launcher faults --out DIR [--jobs 2] [--engine inprocess|distributed] [--seeds 1,2,3]

Each scenario of SUITE runs with every seed (N = 11, 1200 steps of 0.1 s unless a scenario
says otherwise) in the in-process engine (or `launcher spawn`, one process per robot); each
run's outputs go to DIR/<scenario>-s<seed>/. DIR/faults.md and DIR/faults.csv hold one row
per run, DIR/faults_<scenario>.png the swarm-mean error and the number of leaders over
time for every seed, with the faults marked, and DIR/faults_overview.png all scenarios.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from world.faults import (
    Crash,
    Drop,
    FaultPlan,
    Latency,
    Noise,
    Partition,
    Pause,
    Restart,
)

N_ROBOTS = 11
STEPS = 1200
DT_S = 0.1


@dataclass(frozen=True)
class Scenario:
    name: str
    what: str
    plan: FaultPlan


SUITE = (
    Scenario("baseline", "no fault", FaultPlan()),
    Scenario("leader-kill", "leader SIGKILLed at step 300", FaultPlan((Crash(300, "leader"),))),
    Scenario("followers-3", "robots 3, 4, 5 SIGKILLed at step 300",
             FaultPlan((Crash(300, (3, 4, 5)),))),
    Scenario("drop-20", "20 % of deliveries lost, whole run", FaultPlan((Drop(0, 0.2),))),
    Scenario("latency-5", "every delivery 5 ticks late, whole run",
             FaultPlan((Latency(0, 5),))),
    Scenario("jitter-2-6", "deliveries 2 + U{0..4} ticks late, whole run",
             FaultPlan((Latency(0, 2, jitter=4),))),
    Scenario("partition", "{0..4} | {5..10} from step 300, healed at 700",
             FaultPlan((Partition(300, ((0, 1, 2, 3, 4),), until=700),))),
    Scenario("pause", "robot 4 SIGSTOPped at step 300, SIGCONT at 400",
             FaultPlan((Pause(300, (4,), until=400),))),
    Scenario("crash-restart", "robot 4 SIGKILLed at 300, restarted at 500",
             FaultPlan((Crash(300, (4,)), Restart(500, (4,))))),
    Scenario("noise", "range 5 cm and bearing 0.02 rad noise from step 300",
             FaultPlan((Noise(300, range_m=0.05, bearing_rad=0.02),))),
)
SCENARIOS = {s.name: s for s in SUITE}


def _run_one(name: str, seed: int, out: str, engine: str) -> dict[str, Any]:
    """One run (in a worker process); returns its summary."""
    sc = SCENARIOS[name]
    path = Path(out)
    if engine == "inprocess":
        from launcher.engine import run_inprocess
        from model.spec import spec_for

        return run_inprocess(spec_for(N_ROBOTS, STEPS, seed, faults=sc.plan), path)
    path.mkdir(parents=True, exist_ok=True)
    scen = path / "scenario.toml"
    scen.write_text(sc.plan.to_toml())
    # no recording: the suite's two engines do the same work (run_inprocess records nothing)
    subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--n", str(N_ROBOTS),
                    "--steps", str(STEPS), "--seed", str(seed), "--out", str(path), "--quiet",
                    "--no-record", "--scenario", str(scen)], check=False, capture_output=True,
                   timeout=900)
    return json.loads((path / "summary.json").read_text())  # type: ignore[no-any-return]


def _events(summary: dict[str, Any]) -> list[dict[str, Any] | None]:
    """The metrics of a run's fault events, ends of link faults and noise left out (the
    table's rows); [None] for a run without faults."""
    fs = [f for f in summary.get("faults") or [] if not f["kind"].endswith("_end")]
    return fs or [None]


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


COLUMNS = ["scenario", "seed", "event", "step", "mean_error_m", "convergence_step",
           "detection_s", "election_s", "recovery_s", "error_before_m", "error_after_m",
           "leaders_end", "min_sep_after_formed_m"]


def rows_of(name: str, seed: int, s: dict[str, Any]) -> list[dict[str, Any]]:
    return [row(name, seed, s, f or {}) for f in _events(s)]


def row(name: str, seed: int, s: dict[str, Any], f: dict[str, Any]) -> dict[str, Any]:
    lot = s.get("leaders_over_time")
    return {
        "scenario": name, "seed": seed, "event": f.get("kind"), "step": f.get("step"),
        "mean_error_m": s.get("mean_error_m"),
        "convergence_step": s.get("convergence_step"),
        "detection_s": f.get("detection_s"), "election_s": f.get("election_s"),
        "recovery_s": f.get("recovery_s"), "error_before_m": f.get("error_before_m"),
        "error_after_m": f.get("error_after_m"),
        "leaders_end": None if not lot else " ".join(map(str, lot[-1][1])),
        "min_sep_after_formed_m": s.get("min_separation_after_formed_m",
                                        s.get("min_separation_m")),
    }


def write_table(out: Path, rows: list[dict[str, Any]]) -> None:
    with open(out / "faults.csv", "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(rows)
    head = "| " + " | ".join(COLUMNS) + " |"
    sep = "|" + "---|" * len(COLUMNS)
    body = ["| " + " | ".join(_fmt(r[c]) for c in COLUMNS) + " |" for r in rows]
    what = [f"- `{s.name}`: {s.what}" for s in SUITE if any(r["scenario"] == s.name
                                                            for r in rows)]
    (out / "faults.md").write_text("\n".join([
        f"# Fault suite: N = {N_ROBOTS}, {STEPS} steps of {DT_S} s", "", *what, "",
        "One row per fault event; times in s of sim time after the event; `-`: never, or not",
        "a leadership event; mean_error_m, convergence_step, leaders_end and",
        "min_sep_after_formed_m are the run's (docs/faults.md defines every column).", "",
        head, sep, *body,
        ""]))


def _series(run_dir: Path) -> tuple[list[float], list[float], list[int]]:
    t, err, leaders = [], [], []
    with open(run_dir / "swarm.csv") as f:
        for r in csv.DictReader(f):
            t.append(int(r["step"]) * DT_S)
            err.append(float(r["mean_err"]))  # over the followers tracking someone
    lp = run_dir / "leaders.csv"
    if lp.exists():
        with open(lp) as f:
            leaders = [int(r["leaders"]) for r in csv.DictReader(f)]
    return t, err, leaders


def _mark(ax: Any, events: list[dict[str, Any]]) -> None:
    for ev in events:
        ax.axvline(ev["step"] * DT_S, color="k", lw=0.8, ls="--", alpha=0.6)
    for ev in events:
        ax.annotate(ev["kind"], (ev["step"] * DT_S, 1.0), xycoords=("data", "axes fraction"),
                    rotation=90, va="top", ha="right", fontsize=7)


def plot_scenario(out: Path, name: str, seeds: list[int]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, axl) = plt.subplots(2, 1, figsize=(7, 4.2), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    events: list[dict[str, Any]] = []
    for seed in seeds:
        d = out / f"{name}-s{seed}"
        t, err, leaders = _series(d)
        ax.semilogy(t, [max(e, 1e-4) for e in err], lw=1, label=f"seed {seed}")
        if leaders:
            axl.step(t[:len(leaders)], leaders, lw=1, where="post")
        events = json.loads((d / "summary.json").read_text()).get("events", [])
    ax.axhline(0.1, color="r", lw=0.8, alpha=0.7)
    _mark(ax, events)
    ax.set_ylabel("mean error of tracking\nfollowers (m)", fontsize=8)
    ax.set_title(f"{name}: {SCENARIOS[name].what}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    axl.set_ylabel("leaders")
    axl.set_xlabel("sim time (s)")
    axl.set_ylim(-0.2, max(3, axl.get_ylim()[1]))
    fig.tight_layout()
    path = out / f"faults_{name}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_overview(out: Path, names: list[str], seed: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 1.9 * rows), sharex=True, squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        d = out / f"{name}-s{seed}"
        t, err, _ = _series(d)
        ax.semilogy(t, [max(e, 1e-4) for e in err], lw=1)
        ax.axhline(0.1, color="r", lw=0.8, alpha=0.7)
        _mark(ax, json.loads((d / "summary.json").read_text()).get("events", []))
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.supylabel("swarm-mean error (m)", fontsize=8)
    fig.supxlabel("sim time (s)", fontsize=8)
    fig.tight_layout()
    path = out / "faults_overview.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def run_fault_suite(out: Path, jobs: int = 1, engine: str = "inprocess",
                    seeds: tuple[int, ...] = (1,), names: list[str] | None = None,
                    progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run the suite; write the table and plots into `out`; return the table rows."""
    names = names or [s.name for s in SUITE]
    out.mkdir(parents=True, exist_ok=True)
    work = [(n, s) for n in names for s in seeds]
    summaries: dict[tuple[str, int], dict[str, Any]] = {}
    if jobs <= 1:
        for n, s in work:
            summaries[(n, s)] = _run_one(n, s, str(out / f"{n}-s{s}"), engine)
            if progress:
                progress(f"{n} seed {s} done")
    else:
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
            futs = {(n, s): pool.submit(_run_one, n, s, str(out / f"{n}-s{s}"), engine)
                    for n, s in work}
            for key, fut in futs.items():
                summaries[key] = fut.result()
                if progress:
                    progress(f"{key[0]} seed {key[1]} done")
    rows = [r for n, s in work for r in rows_of(n, s, summaries[(n, s)])]
    write_table(out, rows)
    for n in names:
        plot_scenario(out, n, list(seeds))
    plot_overview(out, names, seeds[0])
    return rows
