"""Repeated faults: what a controller does when faults come one after another (docs/faults.md,
"Repeated faults").

Runs the scenario files below through `launcher simulate` (one process per run, so the
command line is exactly what a user runs) over some seeds and reports, per scenario: how many
runs converged (the swarm-mean error stays below 0.1 m to the end), the error after
convergence (mean over the last 100 steps, converged runs), the smallest separation, how
many runs end with a valid V (world.stallmetrics: every follower within 0.3 m of its slot),
the followers farther than 0.1 m from their slot at the end, and the stalled robots.

    nice -n 19 python3 scripts/repeated_faults.py [--seeds 1,...,10] [--jobs 2]
        [--control paper|robust] [--only NAME] [--out runs/repeated] [--table FILE] [--resume]

`--control` is passed to `launcher simulate` only when given. Prints the table, writes it
to --table (default OUT/table.md) and every run's numbers to OUT/results.json.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from multiprocessing import Pool
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
SLOT_STRICT_M = 0.1  # the convergence threshold, applied per follower at the end

# name: (scenario file, N, route, steps)
SCENARIOS: dict[str, tuple[str, int, str, int]] = {
    "two-leader-losses": ("two-leader-losses.toml", 31, "uturn", 2500),
    "three-leader-losses": ("three-leader-losses.toml", 31, "uturn", 2500),
    "partition-heal-running": ("partition-heal-running.toml", 11, "straight", 1500),
    "partition-heal-ended": ("partition-heal-ended.toml", 11, "straight", 1500),
    "restart-during-election": ("restart-during-election.toml", 11, "straight", 1200),
}


def command(name: str, seed: int, out: Path, control: str | None) -> list[str]:
    f, n, route, steps = SCENARIOS[name]
    return [sys.executable, "-m", "launcher.cli", "simulate", "--n", str(n), "--steps",
            str(steps), "--seed", str(seed), "--route", route, "--scenario", str(SCEN / f),
            "--out", str(out), "--quiet", "--no-record",
            *([] if control is None else ["--control", control])]


def one(job: tuple[str, int, Path, str | None, bool]) -> dict[str, Any]:
    name, seed, out, control, resume = job
    done = out / "summary.json"
    if not (resume and done.exists() and json.loads(done.read_text()).get("steps")
            == SCENARIOS[name][3]):
        p = subprocess.run(command(name, seed, out, control), capture_output=True, text=True,
                           cwd=ROOT)
        if p.returncode != 0:
            return {"scenario": name, "seed": seed, "error": p.stderr.strip()[-300:]}
    s = json.loads(done.read_text())
    errs = [e for e in (s.get("slots") or {}).get("errors_m", {}).values() if e is not None]
    return {
        "scenario": name, "seed": seed,
        "converged": s["convergence_step"] is not None,
        "convergence_step": s["convergence_step"],
        "mean_error_m": s["mean_error_m"],
        "min_separation_m": s["min_separation_m"],
        "valid_v": s["valid_v"],
        "v_problems": s["v_problems"] + s.get("slot_problems", []),
        "off_slot_strict": sum(e > SLOT_STRICT_M for e in errs),
        "worst_slot_error_m": max(errs) if errs else None,
        "stalled": (s.get("stalled") or {}).get("ids", []),
        "leaders_at_end": (s.get("leaders_over_time") or [[0, []]])[-1][1],
    }


def fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def table(rows: list[dict[str, Any]], control: str | None) -> str:
    head = ("| scenario | N, route, steps | converged | error after convergence m (median, max) "
            "| min separation m (min) | valid V | followers > 0.1 m off slot (runs) "
            "| stalled robots (seed: ids) |")
    out = [f"Controller: `{control or 'default (paper)'}`; seeds "
           f"{','.join(str(s) for s in sorted({r['seed'] for r in rows}))}.", "", head,
           "|" + "---|" * 8]
    for name, (_, n, route, steps) in SCENARIOS.items():
        rs = [r for r in rows if r["scenario"] == name and "error" not in r]
        if not rs:
            continue
        conv = [r for r in rs if r["converged"]]
        errs = sorted(r["mean_error_m"] for r in conv if r["mean_error_m"] is not None)
        med = errs[len(errs) // 2] if errs else None
        seps = [r["min_separation_m"] for r in rs if r["min_separation_m"] is not None]
        stalls = "; ".join(f"{r['seed']}: {','.join(map(str, r['stalled']))}" for r in rs
                           if r["stalled"]) or "none"
        off = sum(r["off_slot_strict"] > 0 for r in rs)
        out.append(f"| {name} | {n}, {route}, {steps} | {len(conv)}/{len(rs)} | "
                   f"{fmt(med)}, {fmt(errs[-1] if errs else None)} | "
                   f"{fmt(min(seps) if seps else None)} | "
                   f"{sum(bool(r['valid_v']) for r in rs)}/{len(rs)} | {off}/{len(rs)} | "
                   f"{stalls} |")
    failed = [r for r in rows if "error" in r]
    out += [f"\nfailed: {r['scenario']} seed {r['seed']}: {r['error']}" for r in failed]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default=",".join(str(s) for s in range(1, 11)))
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--control", default=None, help="passed to launcher simulate if given")
    p.add_argument("--only", action="append", choices=sorted(SCENARIOS), default=None)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "repeated")
    p.add_argument("--table", type=Path, default=None)
    p.add_argument("--resume", action="store_true",
                   help="reuse the runs of OUT that finished (their summary.json)")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    names = args.only or list(SCENARIOS)
    tag = args.control or "default"
    jobs = [(name, seed, args.out / tag / name / f"s{seed}", args.control, args.resume)
            for name in names for seed in seeds]
    with Pool(max(1, args.jobs)) as pool:
        rows = list(pool.imap(one, jobs))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"results-{tag}.json").write_text(json.dumps(rows, indent=1) + "\n")
    text = table(rows, args.control)
    (args.table or args.out / f"table-{tag}.md").write_text(text)
    print(text)
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
