"""BSO-tuned vs. the best fixed gain set: prints a table and writes docs/comparison.md.

1. The best fixed set is searched offline with the same BSO-OS (agents.bso), each candidate
   scored by whole in-process runs (N = 11, straight, search seeds 101-102, 1000 steps):
   fitness = mean error after convergence + 1 m per run that does not converge.
2. Both controllers then run the straight and U-turn routes at N = 5, 21, 51 on evaluation
   seeds 1..R (disjoint from the search seeds).

    python scripts/compare_tuning.py [--runs 3] [--jobs 2] [--search-gens 5] [--out docs]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from agents.bso import BsoConfig, BsoOs
from agents.robot import DEFAULT_FIXED_GAINS, RobotConfig
from agents.route import named_route
from agents.tuner import GainBounds
from launcher.engine import RunConfig, run_inprocess

STEPS = {("straight", 5): 1000, ("straight", 21): 1500, ("straight", 51): 4000,
         ("uturn", 5): 2500, ("uturn", 21): 2500, ("uturn", 51): 4500}  # = experiments.steps_for
SEARCH_SEEDS = (101, 102)


def one_run(args: tuple) -> dict:  # type: ignore[type-arg]
    n, steps, seed, route, tuning, gains = args
    rc = replace(RobotConfig(), route=named_route(route), tuning=tuning,
                 fixed_gains=tuple(gains))
    s = run_inprocess(RunConfig(n, steps, seed, route, robot=rc), None)
    return {"n": n, "route": route, "tuning": tuning, "seed": seed, "steps": steps,
            "mean_error_m": s["mean_error_m"], "convergence_step": s["convergence_step"],
            "valid_v": s["valid_v"], "min_separation_m": s["min_separation_m"],
            "wall_s": s["timing"]["wall_s"]}


def fitness(res: dict) -> float:  # type: ignore[type-arg]
    err = res["mean_error_m"]
    bad = res["convergence_step"] is None or not res["valid_v"] or err is None
    return (1.0 if bad else 0.0) + (err if err is not None and math.isfinite(err) else 1.0)


def search_fixed(pool: ProcessPoolExecutor, gens: int, pop: int) -> tuple[list[float], float]:
    b = GainBounds()
    lo, hi = np.asarray(b.lower), np.asarray(b.upper)
    opt = BsoOs(BsoConfig(population=pop, horizon_T=gens, step_scale=0.1),
                np.zeros(9), np.ones(9), np.random.default_rng(2024))
    opt.pop[0] = (np.asarray(DEFAULT_FIXED_GAINS) - lo) / (hi - lo)  # the hand-found set

    def evaluate(unit: np.ndarray) -> np.ndarray:
        gains = [lo + u * (hi - lo) for u in unit]
        jobs = [(11, 1000, s, "straight", "fixed", g.tolist()) for g in gains
                for s in SEARCH_SEEDS]
        res = list(pool.map(one_run, jobs))
        f = [np.mean([fitness(r) for r in res[i * 2:(i + 1) * 2]]) for i in range(len(gains))]
        return np.asarray(f)

    t0 = time.monotonic()
    opt.initialize(evaluate)
    print(f"search gen 0: best {opt.best_f:.4f} ({time.monotonic() - t0:.0f} s)", flush=True)
    for g in range(1, gens):
        for _ in range(pop // 4):
            opt.step(evaluate, candidates=4)
        print(f"search gen {g}: best {opt.best_f:.4f} ({time.monotonic() - t0:.0f} s)",
              flush=True)
    return (lo + opt.best_x * (hi - lo)).tolist(), opt.best_f


def summarise(rows: list[dict]) -> dict:  # type: ignore[type-arg]
    out: dict = {}  # type: ignore[type-arg]
    for r in rows:
        key = (r["route"], r["n"], r["tuning"])
        out.setdefault(key, []).append(r)
    table = {}
    for key, rs in sorted(out.items()):
        conv = [r for r in rs if r["convergence_step"] is not None and r["valid_v"]]
        errs = [r["mean_error_m"] for r in conv]
        steps = [r["convergence_step"] for r in conv]
        table[key] = {
            "runs": len(rs), "converged": len(conv),
            "error_m": float(np.mean(errs)) if errs else None,
            "error_sd": float(np.std(errs)) if errs else None,
            "conv_s": float(np.mean(steps)) * 0.1 if steps else None,
            "min_sep_m": min(r["min_separation_m"] for r in rs),
        }
    return table


def write(out_dir: Path, gains: list[float], search_f: float, table: dict, runs: int,  # type: ignore[type-arg]
          wall: float, extra: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = ["| route | N | controller | converged | error after convergence (m) | "
             "convergence time (s) | min separation (m) |", "|---|---|---|---|---|---|---|"]
    for (route, n, tuning), t in table.items():
        name = "BSO-tuned (online)" if tuning == "bso" else "best fixed set"
        err = "-" if t["error_m"] is None else f"{t['error_m']:.4f} ± {t['error_sd']:.4f}"
        conv = "-" if t["conv_s"] is None else f"{t['conv_s']:.1f}"
        lines.append(f"| {route} | {n} | {name} | {t['converged']}/{t['runs']} | {err} | "
                     f"{conv} | {t['min_sep_m']:.3f} |")
    md = out_dir / "comparison.md"
    md.write_text(
        "# BSO-tuned vs. best fixed gains\n\n"
        f"Generated by `python scripts/compare_tuning.py --runs {runs}{extra}` "
        f"({wall / 60:.1f} min on this machine). Seeds 1..{runs} per cell; 'converged' counts "
        "runs whose swarm-mean error stays below 0.1 m to the end with a valid V; the error "
        "and time columns average those runs only.\n\n"
        + (f"Best fixed set found offline (BSO-OS over whole runs, N = 11, straight, seeds "
           f"{SEARCH_SEEDS}; search fitness {search_f:.4f}):\n\n" if math.isfinite(search_f)
           else "Fixed set given with `--fixed-gains` (found by an earlier offline search, "
                "docs/results.md; not searched again):\n\n") +
        "`" + ", ".join(f"{g:.3f}" for g in gains) + "` "
        "(kxp, kxi, kxd, kyp, kyi, kyd, ktp, kti, ktd)\n\n" + "\n".join(lines) + "\n\n"
        "![comparison](comparison.png)\n"
    )
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, field, label in ((axes[0], "error_m", "error after convergence (m)"),
                             (axes[1], "conv_s", "convergence time (s)")):
        keys = sorted({(r, n) for r, n, _ in table})
        x = np.arange(len(keys))
        for off, tuning in ((-0.2, "bso"), (0.2, "fixed")):
            vals = [table.get((r, n, tuning), {}).get(field) or 0.0 for r, n in keys]
            ax.bar(x + off, vals, 0.4, label="BSO online" if tuning == "bso" else "best fixed")
        ax.set_xticks(x, [f"{r}\nN={n}" for r, n in keys])
        ax.set_ylabel(label)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "comparison.png", dpi=80)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--search-gens", type=int, default=5)
    p.add_argument("--search-pop", type=int, default=12)
    p.add_argument("--sizes", default="5,21,51")
    p.add_argument("--out", type=Path, default=Path("docs"))
    p.add_argument("--fixed-gains", default=None,
                   help="9 comma-separated gains: skip the offline search and compare with "
                        "this set (e.g. the one a previous search found)")
    a = p.parse_args(argv)
    fixed = None
    if a.fixed_gains is not None:
        try:
            fixed = [float(x) for x in a.fixed_gains.split(",")]
        except ValueError:
            p.error(f"--fixed-gains must be 9 numbers, got {a.fixed_gains!r}")
        if len(fixed) != 9 or not all(math.isfinite(g) for g in fixed):
            p.error(f"--fixed-gains must be 9 finite numbers, got {a.fixed_gains!r}")
    t0 = time.monotonic()
    with ProcessPoolExecutor(a.jobs) as pool:
        if fixed is None:
            gains, search_f = search_fixed(pool, a.search_gens, a.search_pop)
        else:
            gains, search_f = fixed, math.nan
        print("best fixed gains:", [round(g, 3) for g in gains], flush=True)
        jobs = [(n, STEPS[(route, n)], seed, route, tuning, gains)
                for route in ("straight", "uturn") for n in map(int, a.sizes.split(","))
                for tuning in ("bso", "fixed") for seed in range(1, a.runs + 1)]
        rows = []
        for i, r in enumerate(pool.map(one_run, jobs)):
            rows.append(r)
            print(f"[{i + 1}/{len(jobs)}] {r}", flush=True)
    table = summarise(rows)
    for k, v in table.items():
        print(k, v)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "comparison.json").write_text(json.dumps(
        {"fixed_gains": gains, "rows": rows}, indent=1))
    extra = "" if fixed is None else " --fixed-gains " + ",".join(f"{g:g}" for g in fixed)
    write(a.out, gains, search_f, table, a.runs, time.monotonic() - t0, extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
