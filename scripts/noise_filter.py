"""Sensor noise against the controllers, with and without the slot-error filter.

Range and bearing noise (Gaussian sigmas) is switched on at step 300 of an N = 11 straight
run (before the swarm has formed, at ~40 s) and stays on; the leader's route ends at ~85 s,
so the 1500 steps include 65 s of a standing formation, where noise does the most harm.
For each noise level, controller (BSO-OS online, random search online, the best fixed set)
and filter weight (1 = none, the paper; 0.3: filter and still-slot deadband), `--seeds`
runs; reported: how many converge (error under 0.1 m for good and a valid V) and the error
over the last 100 steps.

    python scripts/noise_filter.py [--seeds 5] [--jobs 2] [--steps 1500]

Prints the table and writes docs/noise.md, docs/noise.json and docs/noise.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from launcher.engine import run_inprocess  # noqa: E402
from launcher.experiments import BEST_FIXED_GAINS  # noqa: E402
from model.spec import spec_for  # noqa: E402
from world.faults import FaultPlan, Noise  # noqa: E402

LEVELS = ((0.0, 0.0), (0.01, 0.005), (0.02, 0.01), (0.05, 0.02))  # range m, bearing rad
CONTROLLERS = {"BSO-OS online (paper)": "bso", "random search online": "random",
               "best fixed set": "fixed"}
FILTERS = (1.0, 0.3)
NOISE_STEP = 300


def one(job: tuple[str, float, tuple[float, float], int, int]) -> dict[str, Any]:
    ctrl, a, (rm, br), seed, steps = job
    tuning = CONTROLLERS[ctrl]
    gains = BEST_FIXED_GAINS if tuning == "fixed" else None
    plan = FaultPlan((Noise(NOISE_STEP, rm, br),)) if rm or br else None
    s = run_inprocess(spec_for(11, steps, seed, tuning=tuning, error_filter=a,
                               fixed_gains=gains, faults=plan), None)
    ok = s["convergence_step"] is not None and s["valid_v"]
    return {"controller": ctrl, "filter": a, "range_m": rm, "bearing_rad": br, "seed": seed,
            "converged": ok, "mean_error_m": s["mean_error_m"],
            "min_separation_m": s["min_separation_m"]}


def table(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for rm, br in LEVELS:
        for ctrl in CONTROLLERS:
            for a in FILTERS:
                rs = [r for r in runs if r["controller"] == ctrl and r["filter"] == a
                      and r["range_m"] == rm and r["bearing_rad"] == br]
                errs = [r["mean_error_m"] for r in rs]
                out.append({"range_m": rm, "bearing_rad": br, "controller": ctrl, "filter": a,
                            "runs": len(rs), "converged": sum(r["converged"] for r in rs),
                            "median_error_m": float(np.median(errs)),
                            "max_error_m": float(np.max(errs)),
                            "min_separation_m": min(r["min_separation_m"] for r in rs)})
    return out


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    x = np.arange(len(LEVELS))
    for k, ctrl in enumerate(CONTROLLERS):
        for a in FILTERS:
            ys = [r["median_error_m"] for r in rows if r["controller"] == ctrl and r["filter"] == a]
            ax.plot(x, ys, marker="o", color=f"C{k}", linestyle="-" if a == 1.0 else "--",
                    label=f"{ctrl}, " + ("no filter" if a == 1.0 else f"filter {a}"))
    ax.set_xticks(x, [f"{rm * 100:.0f} cm, {br} rad" for rm, br in LEVELS])
    ax.set_yscale("log")
    ax.set_xlabel("sensor noise (range, bearing sigmas)")
    ax.set_ylabel("median final error, N = 11 (m)")
    ax.axhline(0.1, color="grey", lw=0.8, ls=":")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "docs")
    a = ap.parse_args()
    jobs = [(c, f, lv, s, a.steps) for lv in LEVELS for c in CONTROLLERS for f in FILTERS
            for s in range(1, a.seeds + 1)]
    t0 = time.monotonic()
    runs = []
    with Pool(a.jobs) as pool:
        for k, r in enumerate(pool.imap_unordered(one, jobs), 1):
            runs.append(r)
            print(f"\r{k}/{len(jobs)} runs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    wall = time.monotonic() - t0
    rows = table(runs)
    cmd = ("python scripts/noise_filter.py " + " ".join(sys.argv[1:])).strip()
    lines = ["# Sensor noise, controllers and the slot-error filter", "",
             f"`{cmd}`: {len(runs)} runs in {wall:.0f} s (N = 11, straight route, "
             f"{a.steps} steps, noise from step {NOISE_STEP}, seeds 1-{a.seeds}; written by "
             "scripts/noise_filter.py, discussed in docs/results.md).", "",
             "| noise (range m, bearing rad) | controller | filter | converged | median final "
             "error (m) | worst final error (m) | min separation (m) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['range_m']}, {r['bearing_rad']} | {r['controller']} | "
                     f"{'none' if r['filter'] == 1.0 else r['filter']} | "
                     f"{r['converged']}/{r['runs']} | {r['median_error_m']:.4f} | "
                     f"{r['max_error_m']:.4f} | {r['min_separation_m']:.3f} |")
    lines += ["", "![noise](noise.png)", ""]
    md = "\n".join(lines)
    print(md)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "noise.md").write_text(md)
    (a.out / "noise.json").write_text(json.dumps({"command": cmd, "wall_s": wall, "rows": rows,
                                                  "runs": runs}, indent=1) + "\n")
    plot(rows, a.out / "noise.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
