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
    python scripts/bench_recording.py --overhead "" --files 51     # the files part only

Each file is loaded twice, both cold (a fresh browser profile, as the first visit of a
user; the page deletes WebAssembly.instantiateStreaming, so Chromium caches no compiled
wasm between loads anyway): as `launcher view --web` serves it (the viewer fetches the file
over HTTP) and as `rerun --web-viewer FILE` does (its gRPC server reads and streams the
file). Beside the wall time, the CPU seconds of the browser's processes and of the server
over the load: they move far less with the machine's load than the wall time does.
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


def load_time(rrd: Path, png: Path, via: str = "http") -> dict[str, Any] | None:
    """What scripts/screenshot_viewer.py saw of one cold load (a fresh browser profile):
    load_s (None: it never held still), its lower bound load_after_s, the page's phases
    and the CPU seconds per process; None when there is no browser."""
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        return None
    p = subprocess.run([sys.executable, str(HERE / "screenshot_viewer.py"), str(rrd),
                        str(png), "--via", via], capture_output=True, text=True, timeout=900)
    lines = [x for x in p.stdout.splitlines() if x.startswith("{")]
    if not lines:
        return {"load_s": None, "error": (p.stderr or "no output").strip()[-300:]}
    out = json.loads(lines[-1])
    return {**out["loads"][0], "via": via, "browser_start_s": out.get("browser_start_s"),
            "server_start_s": out.get("server_start_s")}


FLOOR_DROP = ("/world/", "/robots/")  # the floor file: the N = 51 recording without these


def floor_file(rrd: Path, out: Path) -> Path:
    """The recording without its map and robot series (`rerun rrd filter`, same chunks):
    the swarm plots, events and configuration: what the viewer costs with almost no data."""
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(rrd)).stream()}
    drop = sorted(e for e in paths if e.startswith(FLOOR_DROP))
    args = [x for e in drop for x in ("--drop-entity", e)]
    subprocess.run(["rerun", "rrd", "filter", *args, str(rrd), "-o", str(out)],
                   capture_output=True, check=True, timeout=300)
    return out


def file_row(n: int, pngs: Path | None, floor: bool = False) -> dict[str, Any]:
    steps = FILE_STEPS.get(n, 300)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        s = spawn(n, steps, True, out)
        rrd = out / "run.rrd"
        chunks, warned = rrd_stats(rrd)
        size = rrd.stat().st_size
        png = (pngs or out) / f"bench_n{n}.png"
        web = load_time(rrd, png, "http")
        grpc = load_time(rrd, out / "grpc.png", "grpc")
        row = {"n": n, "steps": steps, "rrd_bytes": size, "chunks": chunks,
               "excess_warning": warned, "mb_per_1000_steps": size / 1e6 * 1000 / steps,
               "load_s": None if web is None else web.get("load_s"), "web": web,
               "grpc": grpc, "ticks_per_s": s.get("timing", {}).get("steps_per_s"),
               "end": (s.get("end") or {}).get("reason")}  # a run that failed says why
        if floor:
            f = floor_file(rrd, out / "floor.rrd")
            row["floor"] = {"rrd_bytes": f.stat().st_size,
                            "web": load_time(f, out / "floor.png", "http")}
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--overhead", default="21,201")
    ap.add_argument("--files", default="11,51,201")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--pngs", type=Path, default=None, help="keep the viewer captures here")
    ap.add_argument("--floor", type=int, default=51,
                    help="also load this N's file without its map and robot series")
    a = ap.parse_args(argv)
    load = [os.getloadavg()[0]]
    rows: dict[str, list[dict[str, Any]]] = {"overhead": [], "files": []}
    for n in [int(x) for x in a.overhead.split(",") if x]:
        rows["overhead"].append(r := overhead(n, a.repeats))
        print(f"overhead N={n}: {r['off']:.1f} ticks/s without, {r['on']:.1f} with "
              f"(cost {100 * r['cost']:.1f} %)", flush=True)
        load.append(os.getloadavg()[0])
    for n in [int(x) for x in a.files.split(",") if x]:
        rows["files"].append(r := file_row(n, a.pngs, floor=n == a.floor))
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
             f"{os.cpu_count()} cores (the machine is shared{autogroup()}).", "",
             "| N | steps | chunks (`rerun rrd stats`) | excess-chunk warning | MB per 1000 "
             "steps | full load, `launcher view --web` | CPU s (browser, server) | full load, "
             "`rerun --web-viewer FILE` | CPU s (browser, server) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows["files"]:
        lines.append(f"| {r['n']} | {r['steps']} | {r['chunks']} | "
                     f"{'yes' if r['excess_warning'] else 'no'} | "
                     f"{r['mb_per_1000_steps']:.1f} | {load_cell(r.get('web'))} | "
                     f"{cpu_cell(r.get('web'))} | {load_cell(r.get('grpc'))} | "
                     f"{cpu_cell(r.get('grpc'))} |")
    for r in rows["files"]:
        if "floor" in r:
            f = r["floor"]
            lines += ["", f"The floor: the N = {r['n']} file without its map and robot series "
                      f"(`rerun rrd filter`: the swarm plots, events, configuration; "
                      f"{f['rrd_bytes'] / 1e6:.1f} MB), `launcher view --web`: "
                      f"{load_cell(f['web'])}, CPU s {cpu_cell(f['web'])}."]
    phases = [(r["n"], r["web"]) for r in rows["files"] if r.get("web")]
    if phases:
        lines += ["", "Where a load goes (`launcher view --web`, seconds from navigation): " +
                  "; ".join(f"N = {n}: wasm (43 MB) fetched {w.get('wasm_fetched', '-')}, "
                            f"compiled {w.get('wasm_ready', '-')}, viewer shown "
                            f"{w.get('canvas_shown', '-')}, recording shown "
                            f"{w.get('recording_shown_s', '-')}, whole "
                            f"{w.get('load_s', '-')} ({w.get('captures', '-')} captures, "
                            f"{w.get('capture_mean_s', '-')} s each)" for n, w in phases) + "."]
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


def autogroup() -> str:
    try:
        on = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return ""
    return ("; the kernel's autogroup scheduling is on, so another session's `nice -n 19` "
            "does not lower its share of the cores") if on else ""


def load_cell(w: dict[str, Any] | None) -> str:
    """"23 s (18-23)": the load time, and the range the probe's captures bound it to."""
    if not w or w.get("load_s") is None:
        return "-"
    lo = w.get("load_after_s")
    return f"{w['load_s']:.0f} s" + ("" if lo is None else f" ({lo:.0f}-{w['load_s']:.0f})")


def cpu_cell(w: dict[str, Any] | None) -> str:
    if not w or "cpu_s" not in w:
        return "-"
    cpu = w["cpu_s"]
    browser = sum(v for k, v in cpu.items() if k.startswith("browser"))
    return f"{browser:.0f}, {cpu.get('server', 0.0):.0f}"


if __name__ == "__main__":
    raise SystemExit(main())
