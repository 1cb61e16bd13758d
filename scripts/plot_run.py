"""Draw a run: trajectories and final follow graph, tracking errors, gains of the followers.

    python scripts/plot_run.py RUN_DIR [--out FILE.png]

Reads RUN_DIR/poses.csv, robots.csv and summary.json (written by `launcher simulate` or
`launcher spawn`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

GAINS = ("kxp", "kxi", "kxd", "kyp", "kyi", "kyd", "ktp", "kti", "ktd")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    for name in ("poses.csv", "robots.csv", "summary.json"):
        if not (a.run / name).exists():
            print(f"plot_run: {a.run / name} does not exist", file=sys.stderr)
            return 2
    s = json.loads((a.run / "summary.json").read_text())
    traj: dict[int, list[tuple[float, float]]] = defaultdict(list)
    with open(a.run / "poses.csv") as f:
        for r in csv.DictReader(f):
            traj[int(r["id"])].append((float(r["x"]), float(r["y"])))
    err: dict[int, list[tuple[int, float]]] = defaultdict(list)
    gains: dict[int, list[tuple[int, list[float]]]] = defaultdict(list)
    with open(a.run / "robots.csv") as f:
        for r in csv.DictReader(f):
            i, k = int(r["id"]), int(r["step"])
            if r["err"] not in ("", "nan"):
                err[i].append((k, float(r["err"])))
            if r["g0"] not in ("", "nan"):
                gains[i].append((k, [float(r[f"g{j}"]) for j in range(9)]))
    fig = plt.figure(figsize=(15, 9))
    ax = fig.add_subplot(2, 3, (1, 4))
    final = {int(k): v for k, v in s["final_poses"].items()}
    sides = {int(k): v for k, v in s.get("final_sides", {}).items()}
    colour = {1: "tab:blue", -1: "tab:red", 0: "grey"}
    for i, pts in traj.items():
        xs, ys = zip(*pts, strict=True)
        c = "black" if i == s["leader_id_final"] else colour[sides.get(i, 0)]
        ax.plot(xs, ys, lw=0.6, color=c, alpha=0.6)
        ax.plot(xs[0], ys[0], "o", ms=3, color=c)
    for i, p in final.items():
        c = "black" if i == s["leader_id_final"] else colour[sides.get(i, 0)]
        ax.arrow(p[0], p[1], 0.5 * math.cos(p[2]), 0.5 * math.sin(p[2]), head_width=0.2,
                 color=c)
    for f, t in s.get("final_targets", {}).items():
        if t is not None:
            a0, b0 = final[int(f)], final[t]
            ax.plot([a0[0], b0[0]], [a0[1], b0[1]], ":", color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_title(f"N = {s['n_robots']}, seed {s['seed']}, {s['route']}: trajectories, final V\n"
                 "(black: leader, blue: left wing, red: right wing)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax2 = fig.add_subplot(2, 3, (2, 3))
    for pts in err.values():
        ks, es = zip(*pts, strict=True)
        ax2.plot([k * s["dt_s"] for k in ks], es, lw=0.6)
    ax2.set_yscale("log")
    ax2.axhline(0.1, ls="--", color="k", lw=0.8)
    ax2.set_title(f"tracking error |(e_x, e_y)| of each follower (mean after convergence "
                  f"{s['mean_error_m']:.4f} m)" if s["mean_error_m"] else "tracking errors")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("m")
    for panel, name in ((5, "kxp"), (6, "kyp")):
        g = fig.add_subplot(2, 3, panel)
        idx = GAINS.index(name)
        for pts in gains.values():
            ks, gs = zip(*pts, strict=True)
            g.plot([k * s["dt_s"] for k in ks], [x[idx] for x in gs], lw=0.5)
        g.set_title(f"gain {name} of each follower (BSO-tuned online)")
        g.set_xlabel("time (s)")
    fig.tight_layout()
    out = a.out or a.run / "run.png"
    fig.savefig(out, dpi=70)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
