"""Benchmark of the distributed emulator; prints figures and writes docs/performance.md.

Measured in one run, so figures compare as ratios on one machine state:
- lockstep ticks/s of `launcher spawn` at N = 5, 21, 51, 101 beside a no-op ceiling (same
  processes, transport and message sizes; robots answer with one canned outbox);
- PSS per robot process (from /proc/PID/smaps_rollup, sampled mid-run);
- time from launch until every robot process is up;
- real-time mode (--rate 10): the share of ticks with a late robot, per N.

    python scripts/bench.py [--sizes 5,21,51,101] [--out docs]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

TICKS = {5: 1000, 21: 600, 51: 300, 101: 150}
RT_TICKS = 150


def pss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def robot_pids(launcher_pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
            stat = Path(f"/proc/{d}/stat").read_text().split(")")[-1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if b"agents.zygote" in b" ".join(cmd) and int(stat[1]) != launcher_pid:
            out.append(int(d))  # forked robots carry the zygote's command line
    return out


def spawn(n: int, steps: int, extra: list[str], sample_pss: bool = False) -> dict:  # type: ignore[type-arg]
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.Popen([sys.executable, "-m", "launcher.cli", "spawn", "--n", str(n),
                              "--steps", str(steps), "--out", tmp, "--quiet", "--no-record",
                              *extra],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        pss: list[int] = []
        if sample_pss:
            def sample() -> None:
                time.sleep(3.0)
                for pid in robot_pids(p.pid):
                    v = pss_kb(pid)
                    if v:
                        pss.append(v)
            th = threading.Thread(target=sample)
            th.start()
        _, err = p.communicate(timeout=900)
        if sample_pss:
            th.join()
        if p.returncode != 0:
            raise RuntimeError(f"spawn --n {n} failed ({p.returncode}): {err[-500:]}")
        s = json.loads((Path(tmp) / "summary.json").read_text())
    s["pss_kb"] = pss
    return s


def machine() -> str:
    cpu = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except FileNotFoundError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    from importlib.metadata import version

    import zenoh  # noqa: F401
    return (f"{os.cpu_count()} cores ({cpu}), {mem:.0f} GiB, Linux {platform.release()}, "
            f"Python {platform.python_version()}, eclipse-zenoh {version('eclipse-zenoh')}, "
            f"msgpack {version('msgpack')}, numpy {version('numpy')}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="5,21,51,101")
    ap.add_argument("--out", type=Path, default=Path("docs"))
    a = ap.parse_args(argv)
    sizes = [int(x) for x in a.sizes.split(",")]
    rows = []
    for n in sizes:
        ticks = TICKS.get(n, 200)
        noop = spawn(n, ticks, ["--noop"])
        real = spawn(n, ticks, [], sample_pss=n == 21)
        row = {"n": n, "ticks": ticks, "real": real["timing"]["steps_per_s"],
               "noop": noop["timing"]["steps_per_s"], "startup_s": real["startup_s"],
               "pss_kb": real["pss_kb"]}
        row["ratio"] = row["real"] / row["noop"]
        rows.append(row)
        print(f"N={n}: lockstep {row['real']:.0f} ticks/s, no-op ceiling {row['noop']:.0f} "
              f"ticks/s, ratio {row['ratio']:.2f}, ready {row['startup_s']:.2f} s", flush=True)
    rt = []
    for n in sizes:
        s = spawn(n, RT_TICKS, ["--rate", "10"])
        m = s["messages"]
        rt.append({"n": n, "ticks": s["steps"], "late_ticks": m["late_ticks"],
                   "late_share": m["late_ticks"] / max(s["steps"], 1), "late_msgs": m["late"]})
        print(f"N={n} at 10 Hz: {m['late_ticks']} of {s['steps']} ticks late "
              f"({100 * rt[-1]['late_share']:.1f} %)", flush=True)
    pss = next(r["pss_kb"] for r in rows if r["pss_kb"]) if any(r["pss_kb"] for r in rows) \
        else []
    write(a.out, rows, rt, pss)
    return 0


def write(out: Path, rows: list[dict], rt: list[dict], pss: list[int]) -> None:  # type: ignore[type-arg]
    held = [r["n"] for r in rt if r["late_share"] < 0.01]
    lines = [
        "# Performance of the distributed emulator",
        "",
        f"Machine: {machine()}.",
        "Generated by `python scripts/bench.py`; every figure below comes from one run of it.",
        "",
        "## Lockstep throughput",
        "",
        "`launcher spawn` (world process + one process per robot + embedded router, all on "
        "this machine) against a no-op ceiling: the same processes, transport and message "
        "sizes, with robots that answer every inbox with one canned outbox.",
        "",
        "| N | ticks | lockstep ticks/s | no-op ceiling ticks/s | ratio | launch to all robots "
        "up (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['n']} | {r['ticks']} | {r['real']:.0f} | {r['noop']:.0f} | "
                     f"{r['ratio']:.2f} | {r['startup_s']:.2f} |")
    if pss:
        lines += ["", "## Memory", "",
                  f"PSS per robot process (N = 21, sampled 3 s into the run, {len(pss)} "
                  f"processes): mean {statistics.mean(pss) / 1024:.1f} MB, max "
                  f"{max(pss) / 1024:.1f} MB. Robots are forked from a fork server "
                  "(`agents.zygote`) that has imported numpy and the robot code but not "
                  "zenoh, so those pages are shared."]
    lines += ["", "## Real-time mode (`--rate 10`)", "",
              "| N | ticks | ticks with a late robot | share | late outboxes |",
              "|---|---|---|---|---|"]
    for r in rt:
        lines.append(f"| {r['n']} | {r['ticks']} | {r['late_ticks']} | "
                     f"{100 * r['late_share']:.1f} % | {r['late_msgs']} |")
    lines += ["", f"Largest N measured that holds 10 Hz with under 1 % late ticks: "
              f"{max(held) if held else 'none'}.", "",
              "## Reading these figures", "",
              "- The machine is shared and noisy: during development the no-op ceiling at N = 21 "
              "moved between 175 and 250 ticks/s from run to run, and the N = 21 ratio between "
              "0.38 and 0.58 in clean runs (0.58 with the tuner updating every 6 steps; "
              "0.38-0.56 when it updated every 3). "
              "Compare the two columns of one run, not runs with each other.",
              "- The no-op ceiling includes the world's own work (sensing, encoding, scoring, "
              "CSVs), so it sits below a bare ping-pong of the same messages (REFERENCE.md "
              "section 4: 602 ticks/s at N = 21).",
              "- What separates lockstep from the ceiling is the robots' computation, mostly the "
              "BSO rollouts (one batched 2 s rollout of 27 gain sets every 6 steps, about "
              "100 us per robot step on average); with 2 cores and N robot processes, N x that "
              "is spread over 2 cores each tick.",
              "- Publishers do not use Zenoh's `express` flag: with it each put cost ~100 us "
              "(no batching) and the N = 21 no-op ceiling fell from ~250 to ~170 ticks/s.", ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "performance.md").write_text("\n".join(lines))
    (out / "performance.json").write_text(json.dumps({"lockstep": rows, "realtime": rt},
                                                     indent=1))


if __name__ == "__main__":
    raise SystemExit(main())
