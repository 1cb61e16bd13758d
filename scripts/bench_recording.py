"""What recording costs and what it gives: ticks/s with and without the recorder, and the
files' chunks, bytes per 1000 steps and full-load time in the web viewer.

Two parts, `launcher spawn` in lockstep, seed 1:

- overhead (N = 21 and 201 by default): runs without and with recording, interleaved
  (without, with, without, with, ...) so both columns see the same machine state, compared
  as medians;
- files (N = 11, 51 and 201): one recorded run each; `rerun rrd stats` gives the chunks and
  whether it warns of excess chunks; scripts/screenshot_viewer.py the time until the web
  viewer holds the whole recording (when chromium is installed).

Writes the section between the bench markers of docs/recording.md and
docs/recording_bench.json.

    python scripts/bench_recording.py [--overhead 21,201] [--files 11,51,201] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

STEPS = {11: 600, 21: 600, 51: 1500, 201: 100}  # overhead runs and files
FILE_STEPS = {11: 600, 51: 1500, 201: 300}
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
HERE = Path(__file__).parent


def spawn(n: int, steps: int, record: bool, out: Path) -> dict[str, Any]:
    """The summary of one `launcher spawn` run into `out`, with "cpu_split": CPU seconds
    per process role over the steady state (scripts/bench.py's Sampler)."""
    sys.path.insert(0, str(HERE))
    from bench import Sampler

    p = subprocess.Popen([sys.executable, "-m", "launcher.cli", "spawn", "--n", str(n),
                          "--steps", str(steps), "--out", str(out), "--quiet",
                          *([] if record else ["--no-record"])],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sampler = Sampler(p, n)
    sampler.start()
    _, err = p.communicate(timeout=1800)
    sampler.join()
    if p.returncode not in (0, 1):  # 1: the run ended but the V is not valid, say
        raise RuntimeError(f"spawn --n {n} failed ({p.returncode}): {err[-500:]}")
    s = dict(json.loads((out / "summary.json").read_text()))
    s["cpu_split"] = sampler.split()
    return s


def recorder_share(s: dict[str, Any]) -> float | None:
    """The recorder's share of the run's CPU over the steady state (None: not sampled)."""
    split = {k: v for k, v in s["cpu_split"].items() if not k.startswith("_")}
    total = sum(split.values())
    return split.get("recorder", 0.0) / total if total > 0 else None


def overhead(n: int, repeats: int) -> dict[str, Any]:
    steps = STEPS.get(n, 200)
    off: list[float] = []
    on: list[float] = []
    shares: list[float] = []
    for _ in range(repeats):
        for record, col in ((False, off), (True, on)):
            with tempfile.TemporaryDirectory() as tmp:
                s = spawn(n, steps, record, Path(tmp))
                if "timing" not in s:  # the run failed: said, and left out of the medians
                    print(f"N={n} {'with' if record else 'without'} recording: the run "
                          f"ended early: {(s.get('end') or {}).get('reason')}", flush=True)
                    continue
                col.append(s["timing"]["steps_per_s"])
                if record and (share := recorder_share(s)) is not None:
                    shares.append(share)
    mid_off, mid_on = statistics.median(off), statistics.median(on)
    return {"n": n, "steps": steps, "off": mid_off, "on": mid_on, "off_all": off,
            "on_all": on, "cost": 1.0 - mid_on / mid_off,
            "recorder_cpu_share": statistics.median(shares) if shares else None}


def rrd_stats(rrd: Path) -> tuple[int, bool]:
    """(chunks, whether `rerun rrd stats` warns that the recording is unoptimized)."""
    p = subprocess.run(["rerun", "rrd", "stats", str(rrd)], capture_output=True, text=True,
                       timeout=300)
    out = p.stdout + p.stderr
    line = next(x for x in out.splitlines() if x.startswith("num_chunks ="))
    return int("".join(c for c in line.split("=")[1] if c.isdigit())), "unoptimized" in out


def load_time(rrd: Path, png: Path) -> float | None:
    """Seconds until the web viewer holds the whole recording (None: no browser)."""
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        return None
    p = subprocess.run([sys.executable, str(HERE / "screenshot_viewer.py"), str(rrd),
                        str(png)], capture_output=True, text=True, timeout=900)
    lines = [x for x in p.stdout.splitlines() if x.startswith("{")]
    return json.loads(lines[-1])["load_s"] if lines else None


def file_row(n: int, pngs: Path | None) -> dict[str, Any]:
    steps = FILE_STEPS.get(n, 300)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        s = spawn(n, steps, True, out)
        rrd = out / "run.rrd"
        chunks, warned = rrd_stats(rrd)
        size = rrd.stat().st_size
        png = (pngs or out) / f"bench_n{n}.png"
        load = load_time(rrd, png)
    return {"n": n, "steps": steps, "rrd_bytes": size, "chunks": chunks,
            "excess_warning": warned, "mb_per_1000_steps": size / 1e6 * 1000 / steps,
            "load_s": load, "ticks_per_s": s.get("timing", {}).get("steps_per_s"),
            "end": (s.get("end") or {}).get("reason")}  # a run that failed says why here


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--overhead", default="21,201")
    ap.add_argument("--files", default="11,51,201")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--pngs", type=Path, default=None, help="keep the viewer captures here")
    a = ap.parse_args(argv)
    load = [os.getloadavg()[0]]
    rows: dict[str, list[dict[str, Any]]] = {"overhead": [], "files": []}
    for n in [int(x) for x in a.overhead.split(",") if x]:
        rows["overhead"].append(r := overhead(n, a.repeats))
        print(f"overhead N={n}: {r['off']:.1f} ticks/s without, {r['on']:.1f} with "
              f"(cost {100 * r['cost']:.1f} %)", flush=True)
        load.append(os.getloadavg()[0])
    for n in [int(x) for x in a.files.split(",") if x]:
        rows["files"].append(r := file_row(n, a.pngs))
        print(f"file N={n}: {r['chunks']} chunks, {r['mb_per_1000_steps']:.1f} MB per 1000 "
              f"steps, load {r['load_s']} s; the run: {r['end']}", flush=True)
        load.append(os.getloadavg()[0])
    write(a.out, rows, a.repeats, load)
    return 0


def write(out: Path, rows: dict[str, list[dict[str, Any]]], repeats: int,
          load: list[float]) -> None:
    sys.path.insert(0, str(HERE))
    from bench import machine

    lines = [BEGIN, "",
             f"Machine: {machine()}. Generated by `python scripts/bench_recording.py` "
             "(`launcher spawn`, lockstep, seed 1, the default inbox lines of robots 0 and 1). "
             f"Load average (1 min) during the runs: {min(load):.1f} to {max(load):.1f} on "
             f"{os.cpu_count()} cores (the machine is shared).", "",
             "| N | steps | chunks (`rerun rrd stats`) | excess-chunk warning | MB per 1000 "
             "steps | full load in the web viewer |", "|---|---|---|---|---|---|"]
    for r in rows["files"]:
        load_s = "-" if r["load_s"] is None else f"{r['load_s']:.0f} s"
        lines.append(f"| {r['n']} | {r['steps']} | {r['chunks']} | "
                     f"{'yes' if r['excess_warning'] else 'no'} | "
                     f"{r['mb_per_1000_steps']:.1f} | {load_s} |")
    lines += ["", f"Recording overhead, medians of {repeats} interleaved runs each:", "",
              "| N | steps | ticks/s without | ticks/s with | cost | the recorder's share of "
              "the run's CPU |", "|---|---|---|---|---|---|"]
    for r in rows["overhead"]:
        share = r.get("recorder_cpu_share")
        lines.append(f"| {r['n']} | {r['steps']} | {r['off']:.1f} | {r['on']:.1f} | "
                     f"{100 * r['cost']:.1f} % | "
                     f"{'-' if share is None else f'{100 * share:.1f} %'} |")
    lines += ["", "Every run: " + "; ".join(
        f"N = {r['n']} without {', '.join(f'{x:.1f}' for x in r['off_all'])}, with "
        f"{', '.join(f'{x:.1f}' for x in r['on_all'])}" for r in rows["overhead"])
        + " ticks/s.", "", END]
    doc = out / "recording.md"
    text = doc.read_text() if doc.exists() else f"{BEGIN}\n{END}\n"
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    doc.write_text(head + "\n".join(lines) + tail)
    (out / "recording_bench.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
