"""`launcher experiment optimizers`: does BSO-OS matter? A comparison that can tell them apart.

Cells: optimizer (BSO-OS, PSO, random search, each online with the same evaluation budget)
x switch margin (0: the best gains are applied at every update, as in the paper's
Algorithm 3; 0.1: the default, adopted only when 10 % better) x sensor noise (none; 2 cm
range and 0.01 rad bearing from step 0) x N (11, 21). Seeds 1..R are paired: one seed is the
same start and the same noise draws in every cell.

Per run: the tail error (summary mean_error_m: the last 100 steps) and whether it converged;
and, at PROBES sampled tuning updates of robot PROBE_ROBOT in the run's second half (the
formed phase), the optimizer's best rollout cost and the cost of the gains it used after
the update, each relative to the best cost known for the same state: the minimum over a long
offline search (BSO-OS, PSO and random search with OFFLINE_EVALS evaluations each, then a
local refinement) and the online values. 1.00 = as good as anything found.

Paired tests per (margin, noise, N): BSO-OS against each baseline on the tail error, over all
seeds (a run that did not converge has a large tail error, an honest loss; one where nobody
tracked at the end counts as 10 m): the sign test (exact two-sided binomial) and the Wilcoxon
signed-rank test (normal approximation with continuity correction; exact enough for n >= 10).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model.faultplan import FaultPlan, Noise
from model.spec import spec_for

OPTIMIZERS = ("bso", "pso", "random")
NAMES = {"bso": "BSO-OS", "pso": "PSO", "random": "random search"}
MARGINS = (0.0, 0.1)
NOISES = (0.0, 0.02)  # range sigma (m); with noise, bearing sigma NOISE_BEARING_RAD
NOISE_BEARING_RAD = 0.01
SIZES = (11, 21)
DEFAULT_SEEDS = 20
PROBE_ROBOT = 1
PROBES = 4  # sampled tuning updates per run
OFFLINE_EVALS = 2000  # per optimizer, per probed state
REFINE_EVALS = 400


@dataclass(frozen=True)
class Cell:
    optimizer: str
    margin: float
    noise_m: float
    n: int

    @property
    def tag(self) -> str:
        return f"{self.optimizer}-m{self.margin}-z{self.noise_m}-n{self.n}"


def steps_for(n: int) -> int:
    from launcher.experiments import steps_for as paper_steps

    return paper_steps(n, "straight")


def plan_of(noise_m: float) -> FaultPlan | None:
    return FaultPlan((Noise(0, noise_m, NOISE_BEARING_RAD),)) if noise_m else None


# -- one run ---------------------------------------------------------------------------------
def run_one(job: tuple[Cell, int, int]) -> dict[str, Any]:
    """One paired run: the in-process tick loop, sampling robot PROBE_ROBOT's updates."""
    from launcher.engine import RobotObjects
    from world.lockstep import TickLoop

    cell, seed, steps = job
    spec = spec_for(cell.n, steps, seed, tuning=cell.optimizer, switch_margin=cell.margin,
                    faults=plan_of(cell.noise_m))
    loop = TickLoop(spec, None, "inprocess")
    robots = RobotObjects(spec, loop.world.ids, None)
    updates: list[tuple[Any, float, float]] = []
    seen = None
    t0 = time.perf_counter()
    for k in range(steps):
        loop.step(k, robots)
        tuner = robots.robots[PROBE_ROBOT].controller.robot.tuner  # the PaperController's
        if tuner is not None and k >= steps // 2 and tuner.last_update is not seen:
            seen = tuner.last_update
            updates.append(seen)  # type: ignore[arg-type]
    s = loop.summary({"steps_per_s": steps / max(time.perf_counter() - t0, 1e-9)})
    probes = [updates[i] for i in np.linspace(0, len(updates) - 1, PROBES).astype(int)] \
        if updates else []
    rel_best, rel_used = [], []
    for st, best_f, used_f in probes:
        known = min(best_known_cost(st, spec.seed), best_f, used_f)
        rel_best.append(best_f / known if known > 0 else 1.0)
        rel_used.append(used_f / known if known > 0 else 1.0)
    err = s["mean_error_m"]
    return {**asdict(cell), "seed": seed, "steps": steps,
            "tail_error_m": err if err is not None else math.nan,
            "converged": s["convergence_step"] is not None and bool(s["valid_v"]),
            "convergence_step": s["convergence_step"], "min_separation_m": s["min_separation_m"],
            "rel_best": rel_best, "rel_used": rel_used}


def _fitness(st: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The online tuner's own evaluation of normalised gains on state `st`."""
    from agents.robot import RobotConfig
    from agents.tuner import OnlineTuner

    cfg = RobotConfig()
    tu = OnlineTuner(cfg.tuner, np.random.default_rng(0), cfg.dt_s, cfg.v_max_mps,
                     cfg.w_max_rps)
    return tu._fitness(st)


def best_known_cost(st: Any, seed: int) -> float:
    """The best cost a long offline search finds for one state (lower bound estimate)."""
    from agents.bso import BsoConfig, BsoOs
    from agents.pso import Pso, PsoConfig, RandomSearch

    f = _fitness(st)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(17,)))
    lo, hi = np.zeros(9), np.ones(9)
    pop = 40
    gens = OFFLINE_EVALS // pop - 1
    best: list[tuple[float, np.ndarray]] = []
    bso = BsoOs(BsoConfig(population=pop, horizon_T=gens, slope_k=gens / 10.0), lo, hi, rng)
    bso.initialize(f)
    for _ in range(gens):
        bso.step(f, candidates=pop)
    best.append((bso.best_f, bso.best_x))
    pso = Pso(PsoConfig(population=pop), lo, hi, rng)
    pso.initialize(f)
    for _ in range(gens):
        pso.step(f, candidates=pop)
    best.append((pso.best_f, pso.best_x))
    rs = RandomSearch(OFFLINE_EVALS, lo, hi, rng)
    rs.initialize(f)
    best.append((rs.best_f, rs.best_x))
    f0, x0 = min(best, key=lambda b: b[0])
    return min(f0, _refine(f, x0, f0, rng))


def _refine(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, fx: float,
            rng: np.random.Generator) -> float:
    """A (1 + 20) evolution strategy from the best found, shrinking steps."""
    sigma = 0.05
    for _ in range(REFINE_EVALS // 20):
        cand = np.clip(x + sigma * rng.standard_normal((20, 9)), 0.0, 1.0)
        fc = f(cand)
        i = int(np.argmin(fc))
        if fc[i] < fx:
            x, fx = cand[i], float(fc[i])
        else:
            sigma *= 0.7
    return fx


# -- statistics ------------------------------------------------------------------------------
def sign_test(diffs: list[float]) -> tuple[int, int, float]:
    """(wins of the first, losses, exact two-sided p) over nonzero paired differences
    (a difference < 0 is a win of the first: its error is lower)."""
    wins = sum(d < 0 for d in diffs)
    losses = sum(d > 0 for d in diffs)
    n = wins + losses
    if n == 0:
        return 0, 0, 1.0
    k = min(wins, losses)
    p = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return wins, losses, min(1.0, 2 * p)


def wilcoxon(diffs: list[float]) -> float:
    """Two-sided p of the Wilcoxon signed-rank test (normal approximation, ties averaged,
    continuity correction), over nonzero differences."""
    d = [x for x in diffs if x != 0 and math.isfinite(x)]
    n = len(d)
    if n == 0:
        return 1.0
    order = sorted(range(n), key=lambda i: abs(d[i]))
    ranks = [0.0] * n
    i = 0
    while i < n:
        j = i
        while j + 1 < n and abs(d[order[j + 1]]) == abs(d[order[i]]):
            j += 1
        for m in range(i, j + 1):
            ranks[order[m]] = (i + j) / 2 + 1
        i = j + 1
    w_plus = sum(r for r, x in zip(ranks, d, strict=True) if x > 0)
    mean = n * (n + 1) / 4
    sd = math.sqrt(n * (n + 1) * (2 * n + 1) / 24)
    z = (abs(w_plus - mean) - 0.5) / sd if sd > 0 else 0.0
    return min(1.0, math.erfc(max(z, 0.0) / math.sqrt(2)))


# -- the experiment --------------------------------------------------------------------------
def cells(sizes: tuple[int, ...]) -> list[Cell]:
    return [Cell(o, m, z, n) for n in sizes for z in NOISES for m in MARGINS for o in OPTIMIZERS]


def run(out: Path, seeds: int, sizes: tuple[int, ...], jobs: int,
        progress: Callable[[str], None] | None = None,
        steps: int | None = None) -> list[dict[str, Any]]:
    out.mkdir(parents=True, exist_ok=True)
    work = [(c, s, steps or steps_for(c.n)) for c in cells(sizes) for s in range(1, seeds + 1)]
    work.sort(key=lambda w: -w[0].n)  # long runs first
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for row in pool.map(run_one, work):
            rows.append(row)
            if progress is not None and (len(rows) % 10 == 0 or len(rows) == len(work)):
                progress(f"{len(rows)}/{len(work)} runs, {time.monotonic() - t0:.0f} s")
    rows.sort(key=lambda r: (r["n"], r["noise_m"], r["margin"], r["optimizer"], r["seed"]))
    write(out, rows, seeds)
    return rows


def _by(rows: list[dict[str, Any]], **want: Any) -> dict[int, dict[str, Any]]:
    return {r["seed"]: r for r in rows if all(r[k] == v for k, v in want.items())}


def table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per cell: medians and, for the baselines, the paired tests against BSO-OS."""
    out = []
    groups = sorted({(r["n"], r["noise_m"], r["margin"]) for r in rows})
    for n, z, m in groups:
        ref = _by(rows, n=n, noise_m=z, margin=m, optimizer="bso")
        for opt in OPTIMIZERS:
            cur = _by(rows, n=n, noise_m=z, margin=m, optimizer=opt)
            errs = [r["tail_error_m"] for r in cur.values()]
            rb = [x for r in cur.values() for x in r["rel_best"]]
            ru = [x for r in cur.values() for x in r["rel_used"]]
            line: dict[str, Any] = {
                "n": n, "noise_m": z, "margin": m, "optimizer": opt, "runs": len(cur),
                "converged": sum(r["converged"] for r in cur.values()),
                "tail_error_median_m": _median(errs), "tail_error_mean_m": _mean(errs),
                "rel_best_median": _median(rb), "rel_used_median": _median(ru)}
            if opt != "bso":
                seeds = sorted(set(ref) & set(cur))
                diffs = [_err(ref[s]) - _err(cur[s]) for s in seeds]
                w, lo, p = sign_test(diffs)
                line.update({"bso_wins": w, "bso_losses": lo, "sign_p": p,
                             "wilcoxon_p": wilcoxon(diffs),
                             "median_ratio_bso_over": _median(
                                 [_err(ref[s]) / _err(cur[s]) for s in seeds
                                  if _err(cur[s]) > 0])})
            out.append(line)
    return out


def _err(r: dict[str, Any]) -> float:
    e = r["tail_error_m"]
    return e if math.isfinite(e) else 10.0  # nobody tracked: counted as a large error


def _median(xs: list[float]) -> float | None:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.median(xs)) if xs else None


def _mean(xs: list[float]) -> float | None:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _f(x: float | None, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def write(out: Path, rows: list[dict[str, Any]], seeds: int) -> None:
    with (out / "optimizers_runs.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["optimizer", "margin", "noise_m", "n", "seed", "tail_error_m", "converged",
                    "convergence_step", "rel_best", "rel_used"])
        for r in rows:
            w.writerow([r["optimizer"], r["margin"], r["noise_m"], r["n"], r["seed"],
                        f"{r['tail_error_m']:.6g}", r["converged"], r["convergence_step"],
                        ";".join(f"{x:.4f}" for x in r["rel_best"]),
                        ";".join(f"{x:.4f}" for x in r["rel_used"])])
    tab = table(rows)
    (out / "optimizers.json").write_text(json.dumps({"seeds": seeds, "table": tab}, indent=1))
    (out / "optimizers.md").write_text(markdown(tab, seeds))
    plot(out, rows, tab)


def markdown(tab: list[dict[str, Any]], seeds: int) -> str:
    head = ("| N | noise | margin | optimizer | converged | tail error median (m) | "
            "best cost / best known | used cost / best known | BSO-OS wins-losses | "
            "sign p | Wilcoxon p |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for t in tab:
        vs = ("-" if t["optimizer"] == "bso" else
              f"{t['bso_wins']}-{t['bso_losses']}")
        lines.append(
            f"| {t['n']} | {'2 cm' if t['noise_m'] else 'none'} | {t['margin']} | "
            f"{NAMES[t['optimizer']]} | {t['converged']}/{t['runs']} | "
            f"{_f(t['tail_error_median_m'])} | {_f(t['rel_best_median'])} | "
            f"{_f(t['rel_used_median'])} | {vs} | "
            f"{_f(t.get('sign_p'), 2) if t['optimizer'] != 'bso' else '-'} | "
            f"{_f(t.get('wilcoxon_p'), 2) if t['optimizer'] != 'bso' else '-'} |")
    return (f"# Optimizer comparison ({seeds} paired seeds per cell)\n\n" + head
            + "\n".join(lines) + "\n")


def plot(out: Path, rows: list[dict[str, Any]], tab: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(r["n"], r["noise_m"], r["margin"]) for r in rows})
    fig, axes = plt.subplots(2, 1, figsize=(max(6.0, 1.6 * len(groups)), 7.5))
    width = 0.25
    for j, opt in enumerate(OPTIMIZERS):
        data = [[_err(r) for r in rows if (r["n"], r["noise_m"], r["margin"]) == g
                 and r["optimizer"] == opt] for g in groups]
        pos = [i + (j - 1) * width for i in range(len(groups))]
        bp = axes[0].boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                             showfliers=True)
        for b in bp["boxes"]:
            b.set_facecolor(f"C{j}")
        rel = [[x for r in rows if (r["n"], r["noise_m"], r["margin"]) == g
                and r["optimizer"] == opt for x in r["rel_used"]] for g in groups]
        axes[1].bar(pos, [float(np.median(x)) if x else np.nan for x in rel], width * 0.9,
                    color=f"C{j}", label=NAMES[opt])
    labels = [f"N={n}\n{'2 cm' if z else 'no noise'}\nmargin {m}" for n, z, m in groups]
    for ax in axes:
        ax.set_xticks(range(len(groups)), labels, fontsize=8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("tail error (m, log)")
    axes[0].set_title("Tail error per run (paired seeds)")
    axes[1].set_ylabel("median cost of gains used / best known")
    axes[1].set_ylim(0.95, None)
    axes[1].legend(fontsize=8)
    axes[1].set_title("How close each optimizer's gains are to the best known, per update")
    fig.tight_layout()
    fig.savefig(out / "optimizers.png", dpi=90)
    plt.close(fig)
