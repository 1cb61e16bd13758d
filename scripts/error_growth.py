"""Why the error after convergence grows with N: a measurement (docs/results.md, Scalability).

Two explanations were open: (a) big swarms converge late and have less of the run left to
settle, (b) something keeps the error up once they have formed. This runs N = 51 on the
paper's 20 m route for longer than the sweep does (`--steps`, default 6000 against 4000) and
on the 100 m route `long` (the leader still moves when the swarm forms), and reports:

- the swarm-mean error averaged over the 100 steps before each 1000-step mark: if (a), it
  keeps falling after convergence;
- per follower, the error over the last 100 steps against its depth in the follow chain
  (hops to the leader) and against whether its slot was still moving when it last took
  its target (before the leader's route ended).

    python scripts/error_growth.py [--n 51] [--seeds 1,2,3] [--steps 6000] [--jobs 2]

Prints a table and writes docs/error_growth.md and docs/error_growth.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
from collections import defaultdict
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.route import LEADER_SPEED_MPS, named_route, route_length  # noqa: E402
from launcher.engine import run_inprocess  # noqa: E402
from model.spec import spec_for  # noqa: E402

WINDOW = 100
STILL_M = 0.05  # a follower this far off its slot at the end counts as "left off"


def depth(i: int, tgt: dict[int, int]) -> int:
    """Hops from follower i to the leader along the final targets (cycles stop)."""
    d, seen = 0, set()
    while tgt.get(i, -1) >= 0 and i not in seen:
        seen.add(i)
        i = tgt[i]
        d += 1
    return d


def one(job: tuple[int, int, str, int]) -> dict[str, Any]:
    n, seed, route, steps = job
    errs: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        s = run_inprocess(spec_for(n, steps, seed, route), out,
                          on_step=lambda k, e: errs.append(e))
        per: dict[int, list[float]] = defaultdict(list)
        tgt: dict[int, int] = {}
        since: dict[int, int] = {}
        last: dict[int, tuple[str, str]] = {}
        with open(out / "robots.csv") as f:
            for r in csv.DictReader(f):
                k, i = int(r["step"]), int(r["id"])
                key = (r["target"], r["side"])
                if last.get(i) != key:
                    since[i], last[i] = k, key
                if k >= steps - WINDOW and r["err"] not in ("", "nan"):
                    per[i].append(float(r["err"]))
                if k == steps - 1:
                    tgt[i] = int(r["target"])
    windows = {}
    for end in range(1000, steps + 1, 1000):
        w = [e for e in errs[end - WINDOW:end] if not math.isnan(e)]
        windows[end] = float(np.mean(w)) if w else None
    route_end_step = round(route_length(named_route(route)) / LEADER_SPEED_MPS / 0.1)
    robots = [{"id": i, "depth": depth(i, tgt), "err": float(np.mean(v)),
               "took_target_step": since[i], "slot_moving": since[i] < route_end_step}
              for i, v in sorted(per.items()) if v]
    return {"n": n, "seed": seed, "route": route, "steps": steps,
            "convergence_step": s["convergence_step"], "mean_error_m": s["mean_error_m"],
            "route_end_step": route_end_step, "windows": windows, "robots": robots}


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for route in sorted({r["route"] for r in runs}):
        rs = [r for r in runs if r["route"] == route]
        bots = [b for r in rs for b in r["robots"]]
        by_depth: dict[str, list[float]] = defaultdict(list)
        for b in bots:
            by_depth["1-8" if b["depth"] <= 8 else "9-16" if b["depth"] <= 16 else "17+"].append(
                b["err"])
        off = [b for b in bots if b["err"] > STILL_M]
        out[route] = {
            "runs": len(rs),
            "by_depth": {k: {"robots": len(v), "mean_err_m": float(np.mean(v))}
                         for k, v in sorted(by_depth.items())},
            "left_off": len(off), "followers": len(bots),
            "left_off_share_of_error": (sum(b["err"] for b in off) / sum(b["err"] for b in bots)
                                        if bots else None),
            "left_off_took_target_after_route_end": sum(not b["slot_moving"] for b in off),
        }
    return out


def markdown(runs: list[dict[str, Any]], summ: dict[str, Any], cmd: str) -> str:
    marks = sorted({int(k) for r in runs for k in r["windows"]})
    lines = ["# Why the error after convergence grows with N", "",
             f"`{cmd}` (written by scripts/error_growth.py; docs/results.md discusses it).", "",
             "Swarm-mean error (m) over the 100 steps before each mark:", "",
             "| route | seed | converged at step | route ends at step | "
             + " | ".join(f"{m}" for m in marks) + " |",
             "|---|---|---|---|" + "---|" * len(marks)]
    for r in runs:
        cells = [("-" if r["windows"].get(m) is None else f"{r['windows'][m]:.4f}")
                 for m in marks]
        lines.append(f"| {r['route']} | {r['seed']} | {r['convergence_step']} | "
                     f"{r['route_end_step']} | " + " | ".join(cells) + " |")
    lines += ["", "Per follower, error over the last 100 steps by depth in the follow chain "
              "(hops to the leader), all seeds:", "",
              "| route | depth 1-8 | depth 9-16 | depth 17+ | followers > 0.05 m off | their share "
              "of the summed error | of them, took their last target after the route ended |",
              "|---|---|---|---|---|---|---|"]
    for route, s in summ.items():
        d = s["by_depth"]
        cell = [f"{d[k]['mean_err_m']:.4f} ({d[k]['robots']})" if k in d else "-"
                for k in ("1-8", "9-16", "17+")]
        share = s["left_off_share_of_error"]
        lines.append(f"| {route} | " + " | ".join(cell) + f" | {s['left_off']} of "
                     f"{s['followers']} | {'-' if share is None else f'{share:.0%}'} | "
                     f"{s['left_off_took_target_after_route_end']} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=51)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--routes", default="straight,long")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "docs")
    a = ap.parse_args()
    seeds = [int(x) for x in a.seeds.split(",")]
    jobs = [(a.n, s, r, a.steps) for r in a.routes.split(",") for s in seeds]
    with Pool(a.jobs) as pool:
        runs = []
        for r in pool.imap(one, jobs):
            runs.append(r)
            w = " ".join("-" if v is None else f"{v:.4f}" for v in r["windows"].values())
            print(f"N={r['n']} {r['route']} seed {r['seed']}: converged at "
                  f"{r['convergence_step']}, windows {w}", flush=True)
    summ = summarize(runs)
    cmd = "python scripts/error_growth.py " + " ".join(sys.argv[1:])
    md = markdown(runs, summ, cmd.strip())
    print(md)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "error_growth.md").write_text(md)
    (a.out / "error_growth.json").write_text(json.dumps(
        {"command": cmd.strip(), "summary": summ,
         "runs": [{k: v for k, v in r.items() if k != "robots"} for r in runs]}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
