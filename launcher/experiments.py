"""The paper's experiments and the baselines, one command each (docs/results.md).

    launcher experiment formation|uturn|scalability|baselines|faults [--out DIR] [--runs R]
        [--sizes 5,11] [--jobs J] [--engine inprocess|distributed] [--steps S]
    launcher experiment baselines [--controllers 'robust bso,robust fixed'] [--merge]

(`faults` is the fault suite of `launcher faults`, N = 11, seeds 1..R: docs/faults.md.)

An experiment is a list of `ExperimentRun`s (one run each: size, seed, route, controller), run in
a process pool (in-process engine) or one `launcher spawn` subprocess at a time per job
(distributed engine), then summarised into DIR: `runs.csv` (one row per run), `table.csv`
and `results.md` (the aggregated table), `series.csv` (each run's swarm-mean error every
`SERIES_EVERY_STEPS`), PNG figures (launcher.plots) and, for the runs the figures draw in
detail, their full outputs under `DIR/runs/` (docs/outputs.md).

The baselines table has a `control` column (`--control paper|robust`, docs/robust.md): the
paper's method under five tuners, and the robust controller under BSO-OS and under its
fixed set (BASELINE_VARIANTS). `--controllers` runs only some of those rows; `--merge` adds
the rows to the runs already in DIR (a row of the same run replaced) and redoes the tables
and figures from all of them, so new rows join a table without re-running the old ones.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.robot import NAIVE_FIXED_GAINS
from launcher.progress import Progress
from model.faultplan import Arrive, Crash, FaultPlan, Noise
from model.spec import RunSpec, spec_for

EXPERIMENTS = ("formation", "uturn", "scalability", "baselines", "faults", "optimizers",
               "robustness")
ENGINES = ("inprocess", "distributed")
DT_S = 0.1  # control step of every run (world.kinematics.DT_S)
PAPER_SIZES = (5, 7, 9, 11, 13, 15, 17, 19, 21, 31, 41, 51)  # section V.D
DEFAULT_SIZES = {"formation": (11,), "uturn": (11,), "scalability": PAPER_SIZES,
                 "baselines": (11, 21), "faults": (11,), "optimizers": (11, 21),
                 "robustness": (11, 21)}
DEFAULT_RUNS = {"formation": 10, "uturn": 10, "scalability": 10, "baselines": 5, "faults": 3,
                "optimizers": 20, "robustness": 10}
SERIES_EVERY_STEPS = 10  # series.csv keeps one sample per second of simulated time
CONVERGED_M = 0.1  # world.metrics.CONVERGED_ERROR_M: "formed" for the transient metrics

# The best fixed gain set found offline by scripts/compare_tuning.py (BSO-OS over whole
# N = 11 straight runs, seeds 101-102, search fitness 0.0087 m; docs/comparison.json). It is
# not agents.robot.DEFAULT_FIXED_GAINS, the hand-found set the search started from.
BEST_FIXED_GAINS = (1.444, 0.152, 0.308, 2.835, 0.141, 3.596, 1.733, 0.059, 3.449)

# controller name -> (RobotConfig.tuning, fixed gains or None)
CONTROLLERS: dict[str, tuple[str, tuple[float, ...] | None]] = {
    "bso": ("bso", None),  # the paper: BSO-OS online
    "pso": ("pso", None),  # another online tuner, same evaluation budget (agents.pso)
    "random": ("random", None),  # uniform random search, same budget: the null tuner
    "best-fixed": ("fixed", BEST_FIXED_GAINS),
    "naive-fixed": ("fixed", NAIVE_FIXED_GAINS),  # a plain P controller, gains 0.5
    "fixed": ("fixed", None),  # the validated set (agents.robot.DEFAULT_FIXED_GAINS)
}
CONTROLLER_LABELS = {"bso": "BSO-OS online (paper)", "pso": "PSO online",
                     "random": "random search online", "best-fixed": "best fixed set",
                     "naive-fixed": "naive fixed set", "fixed": "validated fixed set"}
# the rows of the baselines table per scenario and N: name -> (--control, controller). The
# paper's five first (their runs are those of the table before the control column); then
# the robust controller with its banded BSO-OS and with the fixed set its band is round.
BASELINE_VARIANTS: dict[str, tuple[str, str]] = {
    **{c: ("paper", c) for c in ("bso", "pso", "random", "best-fixed", "naive-fixed")},
    "robust bso": ("robust", "bso"), "robust fixed": ("robust", "fixed")}


def variant_of(r: dict[str, Any]) -> str:
    """The BASELINE_VARIANTS name of a row or table line (old rows have no control: paper)."""
    control = r.get("control") or "paper"
    return r["controller"] if control == "paper" else f"{control} {r['controller']}"


def variant_label(name: str) -> str:
    control, ctrl = BASELINE_VARIANTS[name]
    label = CONTROLLER_LABELS[ctrl]
    return label if control == "paper" else label.replace(" (paper)", "")


def steps_for(n: int, route: str) -> int:
    """Steps per run, growing with N so runs can converge (measured convergence, straight
    route, seeds 1-6: N = 11 at steps 392-491, 21 at 619-789, 51 at 1100-3320 for five of
    six). The straight route takes ~85 s (850 steps); the U-turn ~170 s and converges again
    after the turn."""
    if route == "uturn":
        return 2500 if n <= 21 else 4500
    if n <= 11:
        return 1000
    if n <= 21:
        return 1500
    if n <= 31:
        return 2000
    if n <= 41:
        return 3000
    return 4000


@dataclass(frozen=True)
class Scenario:
    """A row family of the baselines table: a route and, for the scenarios that change the
    swarm under the controller, a fault plan (`scenario_plan`)."""

    name: str
    route: str
    faults: str = ""


BASELINE_SCENARIOS = (Scenario("straight", "straight"),
                      Scenario("U-turn (route turns under the swarm)", "uturn"),
                      Scenario("robots removed (3 followers crash, taken out)", "straight",
                               "removed"),
                      Scenario("robots added (3 set down beside the swarm)", "straight", "added"),
                      Scenario("sensor noise (2 cm, 0.01 rad from the change)", "straight",
                               "noise"))
CHANGED = 3  # robots removed or added by the scenarios that change the swarm
NOISE = (0.02, 0.01)  # range m, bearing rad (sigmas) of the "noise" scenario


def change_step(n: int) -> int:
    """When the swarm changes: 30 s before a plain run of N would end, once it has formed."""
    return steps_for(n, "straight") - 300


def scenario_plan(name: str, n: int) -> FaultPlan:
    """"removed": followers 1..3 crash at change_step and their bodies are taken out (the
    wing re-forms round the gaps); "added": the last 3 robots are not in the world at the
    start and are set down at change_step, each 1.5-4 m from a running robot (world.faults
    Arrive); "noise": Gaussian range and bearing noise (NOISE) on every detection from
    change_step on. All as in `launcher simulate --scenario` (world.faults)."""
    ids = tuple(range(1, 1 + CHANGED)) if name == "removed" else tuple(range(n - CHANGED, n))
    if name == "removed":
        return FaultPlan((Crash(change_step(n), ids, remove=True),))
    if name == "added":
        return FaultPlan((Arrive(change_step(n), ids),))
    if name == "noise":
        return FaultPlan((Noise(change_step(n), range_m=NOISE[0], bearing_rad=NOISE[1]),))
    raise ValueError(f"unknown scenario change {name!r}")


def scenario_toml(name: str, n: int) -> str:
    """The same plan as a scenario file, for `launcher spawn --scenario`."""
    return scenario_plan(name, n).to_toml()


@dataclass(frozen=True)
class ExperimentRun:
    experiment: str
    scenario: str
    n: int
    steps: int
    seed: int
    route: str = "straight"
    controller: str = "bso"
    engine: str = "inprocess"
    keep: bool = False  # keep the run's full outputs (DIR/runs/<tag>) for the figures
    faults: str = ""  # a scenario_plan name, or "" for none
    control: str = "paper"  # ControlSpec.mode (--control)

    @property
    def tag(self) -> str:
        change = f"-{self.faults}" if self.faults else ""
        control = "" if self.control == "paper" else f"-{self.control}"
        return f"{self.route}{change}{control}-{self.controller}-n{self.n}-s{self.seed}"

    @property
    def cost(self) -> int:
        return self.n * self.steps


@dataclass(frozen=True)
class ExperimentConfig:
    name: str
    out: Path
    runs: int
    sizes: tuple[int, ...]
    jobs: int
    engine: str = "inprocess"
    steps: int | None = None  # override steps_for
    quiet: bool = False
    command: str = ""  # the command line, for results.md
    controllers: tuple[str, ...] | None = None  # baselines: only these BASELINE_VARIANTS
    merge: bool = False  # add the rows to those already in `out` (merge_rows)


def plan(cfg: ExperimentConfig) -> list[ExperimentRun]:
    """Every run of the experiment; the first seed of the figure cases keeps its outputs."""
    seeds = range(1, cfg.runs + 1)

    def steps(n: int, route: str) -> int:
        return cfg.steps or steps_for(n, route)

    def spec(scenario: str, n: int, seed: int, route: str, ctrl: str, keep: bool) -> ExperimentRun:
        return ExperimentRun(cfg.name, scenario, n, steps(n, route), seed, route, ctrl, cfg.engine,
                       keep)

    if cfg.name in ("formation", "uturn"):
        route = "straight" if cfg.name == "formation" else "uturn"
        return [spec(route, n, s, route, "bso", s == 1 and n == cfg.sizes[0])
                for n in cfg.sizes for s in seeds]
    if cfg.name == "scalability":
        big = max(cfg.sizes)
        return [spec("straight", n, s, "straight", "bso", s == 1 and n == big)
                for n in cfg.sizes for s in seeds]
    variants = cfg.controllers or tuple(BASELINE_VARIANTS)
    for v in variants:
        if v not in BASELINE_VARIANTS:
            raise ValueError(f"unknown baselines controller {v!r}; controllers: "
                             f"{', '.join(BASELINE_VARIANTS)}")
    out = []
    for sc in BASELINE_SCENARIOS:
        for n in cfg.sizes:
            for control, ctrl in (BASELINE_VARIANTS[v] for v in variants):
                if sc.faults:  # 50 s more after the change, to re-form
                    out += [replace(spec(sc.name, n, s, sc.route, ctrl, False),
                                    faults=sc.faults, steps=cfg.steps or change_step(n) + 800,
                                    control=control)
                            for s in seeds]
                else:
                    out += [replace(spec(sc.name, n, s, sc.route, ctrl, False), control=control)
                            for s in seeds]
    return out


# -- one run ---------------------------------------------------------------------------------
def _transients(strict: list[float]) -> dict[str, float | int | None]:
    """How the swarm-mean error behaves once the swarm first formed (every follower tracking,
    mean below CONVERGED_M): that step, the worst error after it (a turn or a disturbance
    shows here; NaN steps, someone untracked, are skipped) and the mean after it."""
    arr = np.asarray(strict, dtype=float)
    ok = np.flatnonzero(arr < CONVERGED_M)
    if ok.size == 0:
        return {"first_formed_step": None, "peak_after_formed_m": None,
                "mean_after_formed_m": None}
    tail = arr[ok[0]:]
    tail = tail[np.isfinite(tail)]
    return {"first_formed_step": int(ok[0]), "peak_after_formed_m": float(np.max(tail)),
            "mean_after_formed_m": float(np.mean(tail))}


def _row(spec: ExperimentRun, run_dir: Path, times: tuple[float, float],
         kept: bool) -> dict[str, Any]:
    """The run's results from its summary.json and swarm.csv (docs/outputs.md)."""
    s = json.loads((run_dir / "summary.json").read_text())
    tracked, strict = [], []
    with open(run_dir / "swarm.csv") as f:
        for r in csv.DictReader(f):
            e = float(r["mean_err"])
            tracked.append(e)
            strict.append(e if int(r["untracked"]) == 0 else math.nan)
    conv = s.get("convergence_step")
    faults = s.get("faults") or [{}]
    return {
        **{k: v for k, v in asdict(spec).items() if k != "keep"},
        "mean_error_m": s.get("mean_error_m"), "convergence_step": conv,
        "convergence_s": None if conv is None else round(conv * DT_S, 3),
        "valid_v": bool(s.get("valid_v")), "min_separation_m": s.get("min_separation_m"),
        "final_untracked": s.get("final_untracked"), **_transients(strict),
        "recovery_s": faults[0].get("recovery_s"),  # the change's, for the scenarios with one
        "wall_s": times[0], "cpu_s": times[1], "run_dir": str(run_dir) if kept else "",
        "series": tracked[::SERIES_EVERY_STEPS],  # mean over the followers tracking someone
    }


def _cpu_s() -> float:
    """CPU time of this process and its waited-for descendants (a spawn run's processes)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), \
        resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run_spec(run: ExperimentRun) -> RunSpec:
    """The model run spec of one experiment run: the same in both engines."""
    tuning, gains = CONTROLLERS[run.controller]
    plan = scenario_plan(run.faults, run.n) if run.faults else None
    return spec_for(run.n, run.steps, run.seed, run.route, tuning=tuning, fixed_gains=gains,
                    faults=plan, mode=run.control)


def run_inprocess_spec(run: ExperimentRun, run_dir: Path) -> tuple[float, float]:
    """One in-process run writing its outputs to run_dir; returns (wall s, CPU s)."""
    from launcher.engine import run_inprocess

    spec = run_spec(run)
    t0, c0 = time.perf_counter(), _cpu_s()
    run_inprocess(spec, run_dir)
    return time.perf_counter() - t0, _cpu_s() - c0


def run_distributed_spec(run: ExperimentRun, run_dir: Path) -> tuple[float, float]:
    """One `launcher spawn --spec` subprocess writing to run_dir; returns (wall s, CPU s)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "spec-in.json"
    run_spec(run).save(path)
    argv = [sys.executable, "-m", "launcher.cli", "spawn", "--spec", str(path), "--out",
            str(run_dir), "--quiet"]
    t0, c0 = time.perf_counter(), _cpu_s()
    p = subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, text=True)
    if p.returncode != 0 or not (run_dir / "summary.json").exists():
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"spawn {run.tag} ended with {p.returncode}: {tail}")
    return time.perf_counter() - t0, _cpu_s() - c0


def run_one(spec: ExperimentRun, out_root: Path) -> dict[str, Any]:
    """Run a spec; kept runs leave their outputs in out_root/runs/<tag>, the others in a
    temporary folder that is removed once read."""
    run = run_distributed_spec if spec.engine == "distributed" else run_inprocess_spec
    if spec.keep:
        run_dir = out_root / "runs" / f"{spec.engine}-{spec.tag}"
        return _row(spec, run_dir, run(spec, run_dir), kept=True)
    with tempfile.TemporaryDirectory(prefix="bso-exp-") as tmp:
        run_dir = Path(tmp) / spec.tag
        return _row(spec, run_dir, run(spec, run_dir), kept=False)


def _worker(args: tuple[int, ExperimentRun, Path]) -> tuple[int, dict[str, Any]]:
    i, spec, out_root = args
    return i, run_one(spec, out_root)


def run_all(specs: list[ExperimentRun], out_root: Path, jobs: int,
            on_done: Callable[[int, dict[str, Any]], None]) -> list[dict[str, Any]]:
    """Run every spec in `jobs` processes, the most expensive first (load balance); the
    rows come back in the order of `specs`."""
    order = sorted(((i, s, out_root) for i, s in enumerate(specs)), key=lambda a: -a[1].cost)
    rows: dict[int, dict[str, Any]] = {}
    if jobs <= 1 or len(specs) == 1:
        results = map(_worker, order)
        for k, (i, r) in enumerate(results):
            rows[i] = r
            on_done(k + 1, r)
    else:
        # forkserver: workers start from a clean interpreter, never a fork of a process that
        # may have imported zenoh (REFERENCE.md s.5)
        ctx = multiprocessing.get_context("forkserver")
        with ctx.Pool(min(jobs, len(specs))) as pool:
            for k, (i, r) in enumerate(pool.imap_unordered(_worker, order)):
                rows[i] = r
                on_done(k + 1, r)
    return [rows[i] for i in range(len(specs))]


# -- summaries -------------------------------------------------------------------------------
def _mean_sd(vals: list[float]) -> tuple[float | None, float | None]:
    if not vals:
        return None, None
    return float(np.mean(vals)), float(np.std(vals))


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One table row per (scenario, N, control, controller, engine): counts over all runs,
    errors and times (mean, sd) over the runs that converged with a valid V."""
    groups: dict[tuple[str, int, str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        key = (r["scenario"], r["n"], r["controller"], r["engine"], r.get("control") or "paper")
        groups.setdefault(key, []).append(r)
    table = []
    for (scenario, n, ctrl, engine, control), rs in groups.items():
        ok = [r for r in rs if r["convergence_step"] is not None and r["valid_v"]]
        err, err_sd = _mean_sd([r["mean_error_m"] for r in ok])
        conv, conv_sd = _mean_sd([r["convergence_s"] for r in ok])
        peak, peak_sd = _mean_sd([r["peak_after_formed_m"] for r in rs
                                  if r["peak_after_formed_m"] is not None])
        tails = [r["mean_error_m"] for r in rs if r["mean_error_m"] is not None]
        seps = [r["min_separation_m"] for r in rs if r["min_separation_m"] is not None]
        rec, rec_sd = _mean_sd([r["recovery_s"] for r in rs if r.get("recovery_s") is not None])
        n_rec = sum(r.get("recovery_s") is not None for r in rs)
        table.append({
            "scenario": scenario, "n": n, "controller": ctrl, "engine": engine,
            "steps": rs[0]["steps"], "runs": len(rs), "converged": len(ok),
            "error_m": err, "error_sd_m": err_sd, "conv_s": conv, "conv_sd_s": conv_sd,
            "final_error_all_m": float(np.median(tails)) if tails else None,
            "peak_after_formed_m": peak, "peak_sd_m": peak_sd,
            "min_separation_m": min(seps) if seps else None,
            "recovery_s": rec, "recovery_sd_s": rec_sd, "recovered": n_rec,
            "wall_s": float(np.mean([r["wall_s"] for r in rs])),
            "cpu_s": float(np.mean([r["cpu_s"] for r in rs])), "control": control,
        })
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    variants = list(BASELINE_VARIANTS)
    return sorted(table, key=lambda t: (scenarios.index(t["scenario"]), t["n"],
                                        variants.index(v) if (v := variant_of(t)) in variants
                                        else len(variants)))


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def markdown_table(table: list[dict[str, Any]], with_controller: bool) -> str:
    head = ["scenario", "N", *(["control", "controller"] if with_controller else []), "engine",
            "steps",
            "converged", "error after convergence (m)", "convergence time (s)",
            "median final error, all runs (m)", "peak error once formed (m)",
            *(["recovery after the change (s)"] if with_controller else []),
            "min separation (m)", "CPU per run (s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in table:
        err = "-" if t["error_m"] is None else \
            f"{t['error_m']:.4f} ± {t['error_sd_m']:.4f}"
        conv = "-" if t["conv_s"] is None else f"{t['conv_s']:.1f} ± {t['conv_sd_s']:.1f}"
        cells = [t["scenario"], str(t["n"]),
                 *([t["control"], variant_label(variant_of(t))] if with_controller else []),
                 t["engine"], str(t["steps"]), f"{t['converged']}/{t['runs']}", err, conv,
                 _f(t["final_error_all_m"], ".4f"), _f(t["peak_after_formed_m"], ".3f"),
                 *([_recovery(t)] if with_controller else []),
                 _f(t["min_separation_m"], ".3f"), _f(t["cpu_s"], ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _recovery(t: dict[str, Any]) -> str:
    """Mean ± sd of the recovery times, with how many runs recovered (error back under
    0.1 m for good after the change, world.faultmetrics)."""
    if t.get("recovery_s") is None:
        return "-"
    return f"{t['recovery_s']:.1f} ± {t['recovery_sd_s']:.1f} ({t['recovered']}/{t['runs']})"


def _csv_value(v: Any) -> Any:
    return "" if v is None else v


def write_tables(out: Path, rows: list[dict[str, Any]], table: list[dict[str, Any]]) -> None:
    cols = [k for k in rows[0] if k != "series"]
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows([_csv_value(r[c]) for c in cols] for r in rows)
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(table[0]))
        w.writerows([_csv_value(v) for v in t.values()] for t in table)
    with open(out / "series.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scenario", "n", "controller", "engine", "seed", "step", "mean_err",
                    "control"])
        for r in rows:
            for j, e in enumerate(r["series"]):
                w.writerow([r["scenario"], r["n"], r["controller"], r["engine"], r["seed"],
                            j * SERIES_EVERY_STEPS, f"{e:.6g}", r.get("control") or "paper"])


def write_markdown(cfg: ExperimentConfig, out: Path, table: list[dict[str, Any]],
                   figures: list[tuple[str, str]], timing: dict[str, Any]) -> Path:
    ncpu = os.cpu_count()
    text = [f"# Experiment `{cfg.name}`\n",
            f"Command: `{cfg.command}`  \n"
            f"Seeds 1..{cfg.runs} per row, engine {cfg.engine}, {cfg.jobs} job(s) on a "
            f"{ncpu}-core machine; wall time {timing['wall_s'] / 60:.1f} min; CPU time of "
            f"the runs {timing['cpu_s'] / 60:.1f} min (load average {timing['load_start']:.1f} "
            f"at the start, {timing['load_end']:.1f} at the end: the machine may be shared).\n",
            "'converged' counts runs whose swarm-mean error stays below 0.1 m to the end with "
            "every follower tracking and a valid V; error and time columns are mean ± sd over "
            "those runs. 'median final error' is over all runs (last 100 steps); 'peak error "
            "once formed' is the worst swarm-mean error after it first fell below 0.1 m.\n",
            *[f"Merged with the rows of an earlier `{m['command']}` (its runs are not re-run; "
              f"a row of a run made again is replaced).\n" for m in timing.get("merged", [])],
            markdown_table(table, cfg.name == "baselines")]
    text += [f"![{caption}]({name})\n" for name, caption in figures]
    path = out / "results.md"
    path.write_text("\n".join(text))
    return path


def load_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of runs.csv and series.csv, typed as `run_one` returns them."""
    ints = ("n", "steps", "seed", "convergence_step", "final_untracked", "first_formed_step")
    floats = ("mean_error_m", "convergence_s", "min_separation_m", "peak_after_formed_m",
              "mean_after_formed_m", "wall_s", "cpu_s", "recovery_s")
    rows = []
    with open(out / "runs.csv") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = dict(r)
            for k in ints:
                row[k] = None if r[k] == "" else int(r[k])
            for k in floats:
                row[k] = None if r.get(k, "") == "" else float(r[k])
            row["valid_v"] = r["valid_v"] == "True"
            row["control"] = r.get("control") or "paper"  # runs.csv before the control column
            row["series"] = []
            rows.append(row)
    index = {run_key(r): r for r in rows}
    with open(out / "series.csv") as f:
        for s in csv.DictReader(f):
            key = (s["scenario"], int(s["n"]), s["controller"], s["engine"], int(s["seed"]),
                   s.get("control") or "paper")
            index[key]["series"].append(float(s["mean_err"]))
    return rows


def run_key(r: dict[str, Any]) -> tuple[Any, ...]:
    """What names one run of an experiment (its row in runs.csv)."""
    return (r["scenario"], r["n"], r["controller"], r["engine"], r["seed"],
            r.get("control") or "paper")


def merge_rows(old: list[dict[str, Any]], new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of both: a new row replaces an old one of the same run (run_key) in its
    place; the other new rows come after the old ones."""
    fresh = {run_key(r): r for r in new}
    out = [fresh.pop(run_key(r), r) for r in old]
    return out + [r for r in new if run_key(r) in fresh]


def replot(cfg: ExperimentConfig) -> int:
    """Redraw the figures and results.md of a finished experiment from its CSVs."""
    from launcher import plots

    info = json.loads((cfg.out / "experiment.json").read_text())
    rows = load_rows(cfg.out)
    table = aggregate(rows)
    figures = plots.experiment_figures(info["name"], cfg.out, rows, table)
    cfg = replace(cfg, name=info["name"], runs=info["runs"], jobs=info["jobs"],
                  engine=info["engine"], command=info["command"])
    md = write_markdown(cfg, cfg.out, table, figures, info)
    print(f"{cfg.name}: redrew {len(figures)} figures and {md}")
    return 0


# -- the command -----------------------------------------------------------------------------
def run_experiment(cfg: ExperimentConfig) -> int:
    from launcher import plots

    specs = plan(cfg)
    cfg.out.mkdir(parents=True, exist_ok=True)
    bar = Progress(len(specs), cfg.name, enabled=False if cfg.quiet else None)
    t0 = time.monotonic()

    def done(k: int, r: dict[str, Any]) -> None:
        bar.update(k, f"last: N={r['n']} {r['controller']} s{r['seed']} "
                   f"err {_f(r['mean_error_m'], '.3f')} m")

    load0 = os.getloadavg()[0]
    rows = run_all(specs, cfg.out, cfg.jobs, done)
    bar.close()
    wall = time.monotonic() - t0
    timing: dict[str, Any] = {"wall_s": wall, "cpu_s": sum(r["cpu_s"] for r in rows),
                              "load_start": load0, "load_end": os.getloadavg()[0]}
    if cfg.merge and (cfg.out / "runs.csv").exists():
        rows = merge_rows(load_rows(cfg.out), rows)
        prev = json.loads((cfg.out / "experiment.json").read_text())
        timing["merged"] = [*prev.get("merged", []),
                            {k: prev[k] for k in ("command", "runs", "wall_s", "cpu_s")}]
    table = aggregate(rows)
    write_tables(cfg.out, rows, table)
    figures = plots.experiment_figures(cfg.name, cfg.out, rows, table)
    md = write_markdown(cfg, cfg.out, table, figures, timing)
    (cfg.out / "experiment.json").write_text(json.dumps(
        {"name": cfg.name, "command": cfg.command, "runs": cfg.runs, "sizes": cfg.sizes,
         "jobs": cfg.jobs, "engine": cfg.engine, **timing}, indent=1) + "\n")
    conv = sum(t["converged"] for t in table)
    merged = f" (with {len(rows) - len(specs)} earlier rows)" if len(rows) > len(specs) else ""
    print(f"{cfg.name}: {len(specs)} runs in {wall:.0f} s{merged}, {conv} converged; "
          f"table and figures in {md.parent}/ (results.md, table.csv, runs.csv)")
    return 0
