"""`launcher experiment robustness`: the paper's control against `--control robust` (and the
other tuners) under realistic sensing and repeated faults (docs/robust.md).

    launcher experiment robustness [--sizes 11,21] [--runs R] [--jobs J] [--cases a,b]
        [--controllers c,d] [--out DIR] [--merge]

A case is a named fault plan and route (CASES); every case runs for every size, every
controller (CONTROLLERS: control mode x tuning) and seeds 1..R, in-process. Per run: did it
converge (the swarm-mean true error stays below 0.1 m to the end, from a step at least 10 s
before the end), the mean error after
convergence (steps from convergence to the end), the tail error (last 100 steps), the
minimum separation, whether the final follow graph is a valid V. Out: DIR/runs.csv,
DIR/table.csv, DIR/robustness.md and DIR/robustness.png. With `--merge` the new rows join
those already in DIR/runs.csv (a row of the same case, controller, N and seed is replaced),
so controllers or seeds measured at different times make one table.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from launcher.engine import run_inprocess
from launcher.experiments import steps_for
from model.faultplan import (
    Actuation,
    Bias,
    Crash,
    Drop,
    Dropout,
    Fault,
    FaultPlan,
    Noise,
    Partition,
    Restart,
)
from model.spec import spec_for

BEARING_PER_RANGE = 0.4  # rad of bearing sigma per m of range sigma (5 cm -> 0.02 rad)
CONTROLLERS: dict[str, dict[str, Any]] = {  # label -> ControlSpec fields (spec_for)
    "paper": {},
    "paper+filter": {"error_filter": 0.3},  # the paper's with the slot-error filter
    "paper fixed": {"tuning": "fixed"},
    "robust": {"mode": "robust"},
    "robust fixed": {"mode": "robust", "tuning": "fixed"},
    "robust pso": {"mode": "robust", "tuning": "pso"},
    "robust ema": {"mode": "robust", "target_filter": "ema"},  # the slot-error filter (before)
    "robust kalman": {"mode": "robust", "target_filter": "kalman"},  # agents.tracking
    # the ablation of the paper's information (docs/method.md): receivers leave unused
    "paper -prog": {"ignore": ("prog",)},
    "paper -offsets": {"ignore": ("offsets",)},
    "paper -claims": {"ignore": ("claims",)},
    "paper info only": {"ignore": ("prog", "offsets", "claims")},
}
DEFAULT_CONTROLLERS = ("paper", "paper+filter", "robust", "robust fixed")
LEADER_GAP_STEPS = 50  # repeated leader losses: 5 s apart
SETTLED_STEPS = 100  # a run converged this many steps (the tail window) before its end


def _noise(sigma_m: float) -> tuple[Fault, ...]:
    return (Noise(0, sigma_m, BEARING_PER_RANGE * sigma_m),) if sigma_m else ()


def _bias(range_m: float) -> tuple[Fault, ...]:
    """A constant range bias on every robot's detections, with a bearing bias scaled as the
    noise cases' (BEARING_PER_RANGE: 2 cm -> 0.008 rad)."""
    return (Bias(0, range_m, round(BEARING_PER_RANGE * range_m, 6)),)


def _slip(rel: float) -> tuple[Fault, ...]:
    """Wheel slip: the applied v and w each off the command by rel sigma (relative)."""
    return (Actuation(0, v_rel=rel, w_rel=rel),)


def _restart_in_election(n: int, s: int) -> tuple[Fault, ...]:
    """scenarios/restart-during-election.toml scaled to the run: robot 5 crashes at a
    quarter of the run, the leader is lost at 0.4 of it, and robot 5 comes back (a fresh
    process) 1.5 s later, while the election runs (detection ~1.3 s, election ~2.2 s after
    the loss). Robot 5 (robot N - 1 below N = 6) is a follower when the plan is made."""
    loss, rid = s * 2 // 5, min(5, n - 1)
    return (Crash(s // 4, (rid,)), Crash(loss, "leader"), Restart(loss + 15, (rid,)))


def _leader_losses(k: int, first: int) -> tuple[Fault, ...]:
    return tuple(Crash(first + j * LEADER_GAP_STEPS, "leader") for j in range(k))


def _halves(n: int) -> tuple[tuple[int, ...], ...]:
    """The robots split by id into two groups (the leader with the lower half)."""
    return (tuple(range(0, (n + 1) // 2)), tuple(range((n + 1) // 2, n)))


@dataclass(frozen=True)
class Case:
    name: str
    route: str
    plan: Callable[[int, int], tuple[Fault, ...]]  # (n, steps) -> faults


CASES = {
    "clean": Case("clean", "straight", lambda n, s: ()),
    "U-turn": Case("U-turn", "uturn", lambda n, s: ()),
    "noise-2cm": Case("noise-2cm", "straight", lambda n, s: _noise(0.02)),
    "noise-5cm": Case("noise-5cm", "straight", lambda n, s: _noise(0.05)),
    "noise-10cm": Case("noise-10cm", "straight", lambda n, s: _noise(0.10)),
    "loss-10": Case("loss-10", "straight", lambda n, s: (Drop(0, 0.1),)),
    "loss-30": Case("loss-30", "straight", lambda n, s: (Drop(0, 0.3),)),
    "noise-5cm+loss-10": Case("noise-5cm+loss-10", "straight",
                              lambda n, s: _noise(0.05) + (Drop(0, 0.1),)),
    "2 leader losses": Case("2 leader losses", "uturn",
                            lambda n, s: _leader_losses(2, s // 3)),
    "3 leader losses": Case("3 leader losses", "uturn",
                            lambda n, s: tuple(Crash(s * j // 4, "leader") for j in (1, 2, 3))),
    "partition healed en route": Case(
        "partition healed en route", "straight",
        lambda n, s: (Partition(200, _halves(n), 500),)),
    "partition healed after": Case(
        "partition healed after", "straight",
        lambda n, s: (Partition(200, _halves(n), 1000),)),
    # realistic sensing and actuation (docs/faults.md: bias, dropout, actuation), from step 0
    "bias-2cm": Case("bias-2cm", "straight", lambda n, s: _bias(0.02)),
    "bias-5cm": Case("bias-5cm", "straight", lambda n, s: _bias(0.05)),
    "dropout-10": Case("dropout-10", "straight", lambda n, s: (Dropout(0, 0.1),)),
    "dropout-30": Case("dropout-30", "straight", lambda n, s: (Dropout(0, 0.3),)),
    "slip-5": Case("slip-5", "straight", lambda n, s: _slip(0.05)),
    "slip-10": Case("slip-10", "straight", lambda n, s: _slip(0.10)),
    "sensing mix": Case("sensing mix", "straight",  # all four at once, each at its low level
                        lambda n, s: (_noise(0.02) + _bias(0.02) + (Dropout(0, 0.1),)
                                      + _slip(0.05))),
    "restart in election": Case("restart in election", "straight", _restart_in_election),
}
SENSING_CASES = ("bias-2cm", "bias-5cm", "dropout-10", "dropout-30", "slip-5", "slip-10",
                 "sensing mix", "restart in election")
DEFAULT_CASES = ("clean", "noise-2cm", "noise-5cm", "noise-10cm", "loss-10", "loss-30",
                 "noise-5cm+loss-10", "2 leader losses", "partition healed after",
                 *SENSING_CASES)


@dataclass(frozen=True)
class Run:
    case: str
    controller: str
    n: int
    seed: int
    steps: int


def plan(cases: tuple[str, ...], controllers: tuple[str, ...], sizes: tuple[int, ...],
         runs: int, steps: int | None = None) -> list[Run]:
    for c in cases:
        if c not in CASES:
            raise ValueError(f"unknown case {c!r}; cases: {', '.join(CASES)}")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"unknown controller {c!r}; controllers: {', '.join(CONTROLLERS)}")
    return [Run(c, k, n, seed, steps or steps_for(n, CASES[c].route))
            for c in cases for n in sizes for k in controllers for seed in range(1, runs + 1)]


def run_one(r: Run) -> dict[str, Any]:
    case = CASES[r.case]
    spec = spec_for(r.n, r.steps, r.seed, case.route,
                    faults=FaultPlan(case.plan(r.n, r.steps)), **CONTROLLERS[r.controller])
    with tempfile.TemporaryDirectory(prefix="robustness-") as tmp:
        s = run_inprocess(spec, Path(tmp))
        with open(Path(tmp) / "swarm.csv") as f:
            series = [float(row["mean_err"]) for row in csv.DictReader(f)]
    return {"case": r.case, "controller": r.controller, "n": r.n, "seed": r.seed,
            "steps": r.steps, **row_of(s, series, r.steps)}


def row_of(s: dict[str, Any], series: list[float], steps: int) -> dict[str, Any]:
    """A run's row from its summary and its swarm-mean error series (swarm.csv). Converged:
    the swarm-mean error stays below 0.1 m from some step on, and that step is at least
    SETTLED_STEPS before the end (a dip below 0.1 m in the last seconds is not a V)."""
    conv = s.get("convergence_step")
    if conv is not None and conv > steps - SETTLED_STEPS:
        conv = None
    after = None if conv is None else _mean(series[conv:])
    return {"converged": conv is not None, "convergence_s": None if conv is None else conv / 10,
            "error_after_m": after, "tail_error_m": s.get("mean_error_m"),
            "min_separation_m": s.get("min_separation_m"), "valid_v": bool(s.get("valid_v")),
            "problems": "; ".join(s.get("v_problems") or [])[:200]}


PARTIAL = "partial.jsonl"  # DIR/partial.jsonl: the rows of an unfinished experiment


def run_key(r: Run) -> tuple[Any, ...]:
    return (r.case, r.controller, r.n, r.seed, r.steps)


def _row_key(row: dict[str, Any]) -> tuple[Any, ...]:
    return (row["case"], row["controller"], row["n"], row["seed"], row["steps"])


def done_rows(partial: Path | None) -> dict[tuple[Any, ...], dict[str, Any]]:
    """The rows an interrupted experiment saved in `partial` (one JSON object per line; a
    line cut short by the interrupt is skipped)."""
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    if partial is None or not partial.exists():
        return out
    for line in partial.read_text().splitlines():
        try:
            row = json.loads(line)
            out[_row_key(row)] = row
        except (ValueError, KeyError, TypeError):
            continue
    return out


def run_all(runs: list[Run], jobs: int, on_done: Callable[[int, int], None],
            partial: Path | None = None) -> list[dict]:
    """Every run's row, in the plan's order. With `partial`, each row is appended to that
    file as its run ends, and the runs whose rows it already holds (an experiment stopped
    before it finished) are not run again."""
    have = done_rows(partial)
    rows: dict[int, dict[str, Any]] = {i: have[run_key(r)] for i, r in enumerate(runs)
                                       if run_key(r) in have}
    todo = sorted((i for i in range(len(runs)) if i not in rows),
                  key=lambda i: -runs[i].n * runs[i].steps)
    if rows:
        on_done(len(rows), len(runs))
    if partial is not None and partial.exists() and partial.stat().st_size:
        with open(partial, "rb+") as f:  # a line cut short ends where the new ones begin
            f.seek(-1, 2)
            if f.read(1) != b"\n":
                f.write(b"\n")
    if todo:
        ctx = multiprocessing.get_context("forkserver")
        with ctx.Pool(max(1, min(jobs, len(todo)))) as pool:
            it = pool.imap_unordered(_indexed, [(i, runs[i]) for i in todo])
            for i, row in it:
                rows[i] = row
                if partial is not None:
                    partial.parent.mkdir(parents=True, exist_ok=True)
                    with open(partial, "a") as f:
                        f.write(json.dumps(row) + "\n")
                on_done(len(rows), len(runs))
    return [rows[i] for i in range(len(runs))]


def _indexed(a: tuple[int, Run]) -> tuple[int, dict[str, Any]]:
    return a[0], run_one(a[1])


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per (case, n, controller): counts and means over seeds."""
    groups: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["case"], r["n"], r["controller"]), []).append(r)
    table = []
    for (case, n, ctl), rs in groups.items():
        conv = [r for r in rs if r["converged"]]
        after = [r["error_after_m"] for r in conv if r["error_after_m"] is not None]
        seps = [r["min_separation_m"] for r in rs if r["min_separation_m"] is not None]
        table.append({
            "case": case, "n": n, "controller": ctl, "runs": len(rs), "converged": len(conv),
            "error_after_mean_m": _mean(after), "error_after_max_m": max(after, default=None),
            "valid_v": sum(r["valid_v"] for r in rs),
            "min_separation_m": min(seps, default=None),
            "meets": (len(conv) >= math.ceil(0.9 * len(rs)) and bool(after)
                      and max(after) <= 0.05 and min(seps, default=0) >= 0.5)})
    cases, ctls = list(CASES), list(CONTROLLERS)
    return sorted(table, key=lambda t: (cases.index(t["case"]), t["n"],
                                        ctls.index(t["controller"])))


def _mean(v: list[float]) -> float | None:
    return sum(v) / len(v) if v else None


def _fmt(x: float | None, f: str = ".4f") -> str:
    return "-" if x is None else format(x, f)


def markdown(table: list[dict[str, Any]], command: str) -> str:
    """The table as markdown; command: how it was made (markdown, e.g. "`launcher ...`")."""
    lines = [f"Made by {command}.", "",
             "| case | N | controller | converged | error after convergence, mean / max (m) "
             "| valid V | min separation (m) | >= 90 % converge, <= 0.05 m, >= 0.5 m |",
             "|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['case']} | {t['n']} | {t['controller']} | {t['converged']}/"
                     f"{t['runs']} | {_fmt(t['error_after_mean_m'])} / "
                     f"{_fmt(t['error_after_max_m'])} | {t['valid_v']}/{t['runs']} | "
                     f"{_fmt(t['min_separation_m'], '.3f')} | {'yes' if t['meets'] else 'no'} |")
    return "\n".join(lines) + "\n"


def plot(table: list[dict[str, Any]], path: Path) -> None:
    """Converged share per case and controller, one panel per N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = sorted({t["n"] for t in table})
    cases = list(dict.fromkeys(t["case"] for t in table))
    ctls = list(dict.fromkeys(t["controller"] for t in table))
    fig, axes = plt.subplots(len(sizes), 1, figsize=(max(6, 1.1 * len(cases)), 2.6 * len(sizes)),
                             squeeze=False)
    width = 0.8 / max(1, len(ctls))
    for ax, n in zip(axes[:, 0], sizes, strict=True):
        for j, c in enumerate(ctls):
            xs, ys = [], []
            for i, case in enumerate(cases):
                t = next((t for t in table if t["n"] == n and t["case"] == case
                          and t["controller"] == c), None)
                if t is not None:
                    xs.append(i + (j - (len(ctls) - 1) / 2) * width)
                    ys.append(t["converged"] / t["runs"])
            ax.bar(xs, ys, width, label=c)
        ax.set_xticks(range(len(cases)), cases, rotation=20, ha="right", fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"N = {n}\nconverged")
    axes[0, 0].legend(fontsize=8, ncol=len(ctls))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


ROW_KEY = ("case", "controller", "n", "seed")


def load_rows(out: Path) -> list[dict[str, Any]]:
    """DIR/runs.csv back as run_one returned its rows."""
    def num(x: str, f: Callable[[str], Any]) -> Any:
        return None if x == "" else f(x)

    rows = []
    with open(out / "runs.csv") as f:
        for r in csv.DictReader(f):
            rows.append({**r, "n": int(r["n"]), "seed": int(r["seed"]),
                         "steps": int(r["steps"]), "converged": r["converged"] == "True",
                         "valid_v": r["valid_v"] == "True",
                         **{k: num(r[k], float) for k in ("convergence_s", "error_after_m",
                                                         "tail_error_m", "min_separation_m")}})
    return rows


def merged(old: list[dict[str, Any]], new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of both, a new row replacing an old one of the same case, controller, N and
    seed; in the old order, the new ones after."""
    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        return tuple(r[k] for k in ROW_KEY)

    fresh = {key(r): r for r in new}
    out = [fresh.pop(key(r), r) for r in old]
    return out + [r for r in new if key(r) in fresh]


def write(out: Path, rows: list[dict[str, Any]], command: str,
          merge: bool = False) -> list[dict[str, Any]]:
    """Write the experiment to DIR; with merge, joined to the rows already in DIR/runs.csv
    (and the commands that made them, in experiment.json)."""
    out.mkdir(parents=True, exist_ok=True)
    commands = [command]
    if merge and (out / "runs.csv").exists():
        info = json.loads((out / "experiment.json").read_text())
        commands = [*info.get("commands", [info["command"]]), command]
        rows = merged(load_rows(out), rows)
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    table = aggregate(rows)
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    made_by = ", then ".join(f"`{c}`" for c in commands)
    (out / "robustness.md").write_text(markdown(table, made_by))
    (out / "experiment.json").write_text(json.dumps({"command": command,
                                                     "commands": commands}) + "\n")
    plot(table, out / "robustness.png")
    return table
