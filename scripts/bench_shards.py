"""Cost of world shards; prints the figures and writes docs/scaling.md (+ scaling.json).

For N = 201, 501, 1000 and K = 1, 2, 4 (K = 1: the one world process, no shards), one
lockstep `launcher spawn` run each (seed 1, no recording, everything under `nice -n 19`),
in one session so the figures compare within it. Each process measures its own CPU
(time.process_time, all its threads) from tick 10 to its last: the world (the coordinator
when K > 1) in summary `timing.cpu_ms_per_tick`, each shard in `sharding.per_shard`, with
its robots, halo and the halo rows and bytes it sent. Every run's final poses are checked
against `launcher simulate`. From the shard rows a least-squares fit of CPU per tick
against robots owned and halo size, from the coordinator rows one against N; the model
for 10 000 and 100 000 robots at 10 Hz is built on those (assumptions in the doc).

    nice -n 19 python scripts/bench_shards.py [--sizes 201,501,1000] [--shards 1,2,4]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
STEPS = {201: 120, 501: 70, 1000: 45}
TICK_MS = 100.0  # 10 Hz
BEGIN, END = "<!-- bench_shards: begin -->", "<!-- bench_shards: end -->"
ROBOT_MS = 0.5  # CPU per robot process per tick, docs/performance.md ("Where spawn's time goes")


def spawn(n: int, k: int, steps: int, out: Path) -> dict[str, Any]:
    cmd = ["nice", "-n", "19", sys.executable, "-m", "launcher.cli", "spawn", "--n", str(n),
           "--steps", str(steps), "--seed", "1", "--no-record", "--quiet", "--out", str(out)]
    if k > 1:
        cmd += ["--shards", str(k)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    s = dict(json.loads((out / "summary.json").read_text()))
    if p.returncode != 0:  # reported as a failed row, the run kept for a look
        keep = Path(tempfile.gettempdir()) / f"bench-shards-failed-n{n}k{k}-{os.getpid()}"
        subprocess.run(["cp", "-r", str(out), str(keep)], check=False)
        (keep / "stderr.txt").write_text(p.stderr)
        print(f"FAILED N={n} K={k}: {s.get('end', {}).get('reason')} (kept in {keep})",
              flush=True)
        s["failed"] = True
    s["bench_wall_s"] = time.monotonic() - t0
    return s


def reference(n: int, steps: int) -> dict[str, Any]:
    from launcher.engine import run_inprocess
    from model.spec import spec_for

    return run_inprocess(spec_for(n, steps, 1), None)


def rows_of(n: int, k: int, s: dict[str, Any], equal: bool) -> dict[str, Any]:
    t = s["timing"]
    row: dict[str, Any] = {"n": n, "k": k, "steps": s["steps"], "equal": equal,
                           "ticks_per_s": t["steps_per_s"], "world_cpu_ms": t["cpu_ms_per_tick"]}
    if k > 1:
        sh = s["sharding"]
        ticks = s["steps"]
        row["shards"] = [{"owned": p["owned_mean"], "halo": p["halo_mean"],
                          "cpu_ms": p["cpu_ms_per_tick"],
                          "halo_rows_per_tick": p["halo_rows_sent"] / ticks,
                          "halo_kb_per_tick": p["halo_bytes_sent"] / ticks / 1024}
                         for p in sh["per_shard"]]
        row["crossings"] = sh["crossings"]
        row["rebalanced"] = sh["rebalanced"]
        row["msgs_between_shards_per_tick"] = k * (k - 1)
        row["msgs_world_shards_per_tick"] = 1 + k
    return row


def fit(rows: list[dict[str, Any]]) -> dict[str, Any]:
    shard = [(p["owned"], p["halo"], p["cpu_ms"]) for r in rows if r["k"] > 1
             for p in r["shards"] if p["cpu_ms"] is not None]
    a = np.array([[1.0, o, h] for o, h, _ in shard])
    y = np.array([c for _, _, c in shard])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    coord = [(r["n"], r["world_cpu_ms"]) for r in rows if r["k"] > 1]
    one = [(r["n"], r["world_cpu_ms"]) for r in rows if r["k"] == 1]

    def line(pts: list[tuple[float, float]]) -> list[float]:
        if len(pts) < 2:
            return [math.nan, math.nan]
        x = np.array([p[0] for p in pts])
        return np.polyfit(x, np.array([p[1] for p in pts]), 1)[::-1].tolist()

    row_bytes = [p["halo_kb_per_tick"] * 1024 / p["halo_rows_per_tick"] for r in rows
                 if r["k"] > 1 for p in r["shards"] if p["halo_rows_per_tick"] > 0]
    return {"shard_ms": coef.tolist(), "coordinator_ms": line(coord), "one_world_ms": line(one),
            "halo_row_bytes": float(np.mean(row_bytes)) if row_bytes else math.nan}


def v_halo(rows: list[dict[str, Any]]) -> float:
    """The mean halo of a shard on the V at the largest N measured with the most shards."""
    # (the V measured is still forming: its wings not yet straight, so an upper bound)
    big = max((r for r in rows if r["k"] > 1), key=lambda r: (r["n"], r["k"]))
    return float(np.mean([p["halo"] for p in big["shards"]]))


def model(f: dict[str, Any], n: int, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Shards and machines for n robots at 10 Hz under the doc's assumptions, for the V
    (halo per shard as measured: a line's border robots do not grow with N) and for a
    dense flock at the start density, cut in strips (the rule built) or square tiles."""
    from world import placement

    a, b, c = f["shard_ms"]
    d, e = f["coordinator_ms"]
    side = placement.area_for(n)
    density = n / side**2
    budget = TICK_MS / 2  # a shard may use half the tick: the tick is a chain of steps
    halos = {"V (strips)": lambda k: v_halo(rows),
             "dense flock, strips": lambda k: 2 * 10.0 * side * density,
             "dense flock, square tiles": lambda k: 4 * 10.0 * side / math.sqrt(k) * density}
    out: dict[str, Any] = {"n": n, "coordinator_ms": d + e * n,
                           "robot_cores": n * ROBOT_MS * 10 / 1000, "cases": {}}
    for name, halo_of in halos.items():
        case: dict[str, Any] = {"shards": None}
        for k in range(2, 20001):
            owned, halo = n / k, min(n - n / k, halo_of(k))
            ms = a + b * owned + c * halo
            if ms <= budget:
                case = {"shards": k, "shard_ms": ms, "owned": owned, "halo": halo}
                break
        out["cases"][name] = case
    return out


def write(out: Path, rows: list[dict[str, Any]], f: dict[str, Any], models: list[dict[str, Any]],
          wall_s: float, failed: list[str] | tuple[str, ...] = ()) -> None:
    from importlib.metadata import version

    cpu = platform.processor() or platform.machine()
    lines = ["# (measured)", "", "## Measured", "",
             f"Machine: {os.cpu_count()} cores ({cpu}), Linux {platform.release()}, Python "
             f"{platform.python_version()}, eclipse-zenoh {version('eclipse-zenoh')}, numpy "
             f"{np.__version__}. Generated by `nice -n 19 python scripts/bench_shards.py` in "
             f"{wall_s / 60:.0f} min; every figure below comes from that one run. The machine "
             "is shared with other work (load average well above its 2 cores) and everything "
             "ran under `nice -n 19`: compare figures within this table, not with other "
             "documents; wall-clock rates here are far below what an idle machine gives.", "",
             "## What was measured", "",
             "One lockstep `launcher spawn` per row (seed 1, no recording, real robot "
             "processes over one Zenoh router on loopback). CPU is each process's own "
             "`time.process_time()` (all its threads, Zenoh's included) from tick 10 to its "
             "last, per tick. K = 1 is the one world process. For K > 1, `world` is the "
             "coordinator (fault plan, liveness, scoring, ground truth, summary) and each "
             "shard's robots and halo are means over the ticks. `equal`: final poses equal "
             "to `launcher simulate` (exactly; the tests ask for 1e-9).", "",
             "| N | K | ticks | equal | ticks/s | world CPU ms/tick | per shard: robots / halo "
             "/ CPU ms per tick | halo rows per tick (all shards) | halo KB per tick | "
             "messages per tick shard-shard, world-shards | crossings, rebalanced |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["k"] == 1:
            lines.append(f"| {r['n']} | 1 | {r['steps']} | {r['equal']} | "
                         f"{r['ticks_per_s']:.1f} | {r['world_cpu_ms']:.1f} | - | - | - | - | - |")
            continue
        per = "; ".join(f"{p['owned']:.0f} / {p['halo']:.0f} / {p['cpu_ms']:.1f}"
                        for p in r["shards"])
        rows_t = sum(p["halo_rows_per_tick"] for p in r["shards"])
        kb = sum(p["halo_kb_per_tick"] for p in r["shards"])
        lines.append(f"| {r['n']} | {r['k']} | {r['steps']} | {r['equal']} | "
                     f"{r['ticks_per_s']:.1f} | {r['world_cpu_ms']:.1f} | {per} | {rows_t:.0f} | "
                     f"{kb:.1f} | {r['msgs_between_shards_per_tick']}, "
                     f"{r['msgs_world_shards_per_tick']} | {r['crossings']}, "
                     f"{r['rebalanced']} |")
    lines += ["", "Reading the table: on this one 2-core machine ticks/s does not improve with "
              "K: the robot processes' CPU dominates (N x ~0.5 ms a tick) and a sharded tick "
              "has two more hops (control message, reports). What shards change is where "
              "the world's work runs, which is what lets it spread over machines, at a price "
              "in total CPU (each robot's outbox is decoded by its shard and again by the "
              "coordinator, one Zenoh subscription per robot instead of one for all, the "
              "halos):"]
    for n in sorted({r["n"] for r in rows}):
        one = [r for r in rows if r["n"] == n and r["k"] == 1]
        for r in (r for r in rows if r["n"] == n and r["k"] > 1):
            if one:
                top = max(p["cpu_ms"] for p in r["shards"])
                total = r["world_cpu_ms"] + sum(p["cpu_ms"] for p in r["shards"])
                lines.append(f"- N = {n}, K = {r['k']}: the one world's "
                             f"{one[0]['world_cpu_ms']:.0f} ms of CPU a tick becomes "
                             f"{r['world_cpu_ms']:.0f} ms in the coordinator and at most "
                             f"{top:.0f} ms in a shard; {total:.0f} ms in all, "
                             f"{total / one[0]['world_cpu_ms']:.1f} x the one world's.")
    a, b, c = f["shard_ms"]
    d, e = f["coordinator_ms"]
    g0, g1 = f["one_world_ms"]
    if failed:
        lines += ["", "Runs that did not end whole (not in the table or the fits): "
                  + "; ".join(failed) + "."]
    lines += ["", "## Fits", "",
              f"- a shard's CPU per tick = {a:.2f} ms + {b * 1000:.0f} us x robots owned + "
              f"{c * 1000:.0f} us x halo robots (least squares over the shard rows)",
              f"- the coordinator's CPU per tick = {d:.2f} ms + {e * 1000:.0f} us x N",
              f"- the one world's (K = 1) CPU per tick = {g0:.2f} ms + {g1 * 1000:.0f} us x N",
              f"- a halo row (one robot's pose and broadcast to one shard) is "
              f"{f['halo_row_bytes']:.0f} bytes of msgpack", ""]
    lines += ["## A model for 10 000 and 100 000 robots at 10 Hz", "",
              "Assumptions (each one a reason the figures below may be wrong):", "",
              f"- the fits above hold linearly beyond N = {max(r['n'] for r in rows)}, the "
              "largest measured (the grid sensing is O(N); the "
              "coordinator's `min_separation` is O(N^2) and is not in the fit's linear "
              "term, so the coordinator figure is optimistic);",
              "- a shard may spend half the 100 ms tick (a lockstep tick is a chain: control "
              "message, shards, robots, shards, reports; the other half is the robots' step "
              "and the hops, ~0.2 ms each on a LAN);",
              f"- on the V a shard's halo stays what it is at N = "
              f"{max(r['n'] for r in rows)} with the most shards ({v_halo(rows):.0f} robots): "
              "a cut crosses the V's two wings, and the robots "
              "within 10 m of it do not grow with N;",
              "- a dense flock is as dense as the swarm at its start (placement.area_for); "
              "in strips (the rule built) a halo is the robots within 10 m of two borders "
              "(2 x 10 m x side x density), whatever K; in square tiles (not built: a 2-D "
              "cut, e.g. recursive bisection) it is 4 x 10 m x side / sqrt(K) x density;",
              f"- a robot process costs {ROBOT_MS} ms of CPU per tick (docs/performance.md), "
              "so robots need N x 0.5 ms x 10 Hz of cores whatever the world does;",
              "- one process per shard per core; 32-core machines.", "",
              "| N | swarm | shards needed (CPU per tick each) | robots + halo per shard | "
              "coordinator CPU per tick | cores for the robots | machines (32 cores) |",
              "|---|---|---|---|---|---|---|"]
    for m in models:
        for name, cs in m["cases"].items():
            if cs["shards"] is None:
                lines.append(f"| {m['n']} | {name} | none fits | - | "
                             f"{m['coordinator_ms']:.0f} ms | {m['robot_cores']:.0f} | - |")
                continue
            cores = m["robot_cores"] + cs["shards"] + 1
            lines.append(f"| {m['n']} | {name} | {cs['shards']} ({cs['shard_ms']:.0f} ms) | "
                         f"{cs['owned']:.0f} + {cs['halo']:.0f} | {m['coordinator_ms']:.0f} ms "
                         f"| {m['robot_cores']:.0f} | {math.ceil(cores / 32)} |")
    lines += ["", "Reading the model:", "",
              "- The shards scale while their halos stay small: on the V (the paper's "
              "formation) and in square tiles. In strips a dense flock's halo is a fixed "
              "band two sensor ranges wide, so past some K more shards stop helping: that is "
              "when the rule needs a 2-D cut. The robots dominate the machine count (one "
              "process per robot, measured elsewhere).",
              "- The coordinator does not: it still decodes every outbox, scores every robot "
              "and publishes the whole ground truth once a tick (\"the recorder and the "
              "summary see one world\"). At 10 000 robots its CPU per tick is past the 100 ms "
              "tick; at 100 000 it is seconds. Holding 10 Hz there needs the scoring and the "
              "truth split too (each shard scores its robots and publishes its part of the "
              "truth; the coordinator only adds K partial sums, and the recorder reads K "
              f"streams). Not built: today's coordinator caps a 10 Hz run at about N = "
              f"{(TICK_MS - d) / e:.0f}, where its line crosses 100 ms.",
              "- Between shards: K (K - 1) halo messages a tick (each shard sends every "
              "other shard one, empty or not, so a receiver knows it has them all), K reports "
              "and 1 control message. At K = 100 that is 9 900 halo messages a tick; with "
              "strips only the two neighbours have rows, so sending to neighbours only (from "
              "the map, which every shard has) would make it 2 K. Not built.", ""]
    (out / "scaling.json").write_text(json.dumps({"rows": rows, "fit": f, "models": models,
                                                  "wall_s": wall_s, "failed": list(failed)},
                                                 indent=1) + "\n")
    doc = out / "scaling.md"
    text = "\n".join(lines[2:]) + "\n"  # the title stays the doc's
    old = doc.read_text() if doc.exists() else "# Scaling the world: shards\n\n" + BEGIN + \
        "\n" + END + "\n"
    if BEGIN not in old or END not in old:
        raise SystemExit(f"{doc}: no {BEGIN} ... {END} section to replace")
    head, rest = old.split(BEGIN, 1)
    doc.write_text(head + BEGIN + "\n" + text + END + rest.split(END, 1)[1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", default="201,501,1000")
    p.add_argument("--shards", default="1,2,4")
    p.add_argument("--out", type=Path, default=ROOT / "docs")
    p.add_argument("--from-json", type=Path, default=None,
                   help="rewrite the doc from a saved scaling.json (no runs)")
    a = p.parse_args(argv)
    if a.from_json is not None:
        saved = json.loads(a.from_json.read_text())
        f = fit(saved["rows"])
        write(a.out, saved["rows"], f, [model(f, n, saved["rows"]) for n in (10_000, 100_000)],
              saved["wall_s"], saved.get("failed", ()))
        return 0
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="bench-shards-") as tmp:
        for n in (int(x) for x in a.sizes.split(",")):
            steps = STEPS.get(n, 60)
            ref = reference(n, steps)
            for k in (int(x) for x in a.shards.split(",")):
                s = spawn(n, k, steps, Path(tmp) / f"n{n}k{k}")
                if s.get("failed"):
                    failed.append(f"N = {n}, K = {k}: {s['end']['reason']}")
                    continue
                row = rows_of(n, k, s, s["final_poses"] == ref["final_poses"])
                rows.append(row)
                print(f"BENCH {json.dumps(row)}", flush=True)
    f = fit(rows)
    models = [model(f, n, rows) for n in (10_000, 100_000)]
    print(f"FIT {json.dumps(f)}")
    for m in models:
        print(f"MODEL {json.dumps(m)}")
    write(a.out, rows, f, models, time.monotonic() - t0, failed)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
