"""The golden runs: summaries of a handful of default and faulty runs saved before the
run-spec / tick-loop refactor (issue 11), re-run by tests/test_golden.py and compared key
by key apart from timing. `python tests/golden_runs.py` rewrites tests/golden/*.json (only
ever do that for a change that is meant to change results, and say why in the commit).

Each case is a `launcher` command line (both engines, N = 5..21, with and without loss,
kills, noise, the whole example scenario, every tuning and behaviour)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden"
SCEN = HERE.parent / "scenarios" / "example.toml"

CASES: dict[str, list[str]] = {
    "sim-n5": ["simulate", "--n", "5", "--steps", "300", "--seed", "1"],
    "sim-n11-uturn": ["simulate", "--n", "11", "--steps", "500", "--seed", "2",
                      "--route", "uturn"],
    "sim-n21": ["simulate", "--n", "21", "--steps", "300", "--seed", "3"],
    "sim-n7-fixed": ["simulate", "--n", "7", "--steps", "300", "--seed", "1",
                     "--tuning", "fixed"],
    "sim-n7-pso": ["simulate", "--n", "7", "--steps", "200", "--seed", "4", "--tuning", "pso"],
    "sim-n7-random": ["simulate", "--n", "7", "--steps", "200", "--seed", "4",
                      "--tuning", "random"],
    "sim-n9-flocking": ["simulate", "--n", "9", "--steps", "200", "--seed", "1",
                        "--behaviour", "flocking"],
    "sim-n11-drop-kill": ["simulate", "--n", "11", "--steps", "500", "--seed", "1",
                          "--drop", "0.2", "--kill-leader-at", "200", "--kill", "3@250"],
    "sim-n9-noise-filter": ["simulate", "--n", "9", "--steps", "400", "--seed", "2",
                            "--error-filter", "0.3", "--scenario", "NOISE"],
    "sim-n11-example": ["simulate", "--n", "11", "--steps", "1000", "--seed", "1",
                        "--scenario", str(SCEN)],
    "sim-n11-latency": ["simulate", "--n", "11", "--steps", "300", "--seed", "5",
                        "--latency", "2", "--jitter", "2"],
    "spawn-n5": ["spawn", "--n", "5", "--steps", "300", "--seed", "1"],
    "spawn-n11-drop-kill": ["spawn", "--n", "11", "--steps", "500", "--seed", "1",
                            "--drop", "0.2", "--kill-leader-at", "200", "--kill", "3@250"],
    "spawn-n9-noise-filter": ["spawn", "--n", "9", "--steps", "400", "--seed", "2",
                              "--error-filter", "0.3", "--scenario", "NOISE"],
    "spawn-n21": ["spawn", "--n", "21", "--steps", "200", "--seed", "3"],
}
NOISE_TOML = '[[fault]]\nkind = "noise"\nstep = 0\nrange_m = 0.01\nbearing_rad = 0.01\n'

# run-dependent, not results: wall clock, pids, start-up time, the command line
VOLATILE = {"timing", "launcher_wall_s", "startup_s", "processes", "wall_s", "ready_s",
            "liveliness_events", "command_line", "spec", "timeline"}


NESTED_VOLATILE = {"pid", "wall_s"}  # inside fault actions: which process, when on the clock


def _strip(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _strip(x) for k, x in v.items() if k not in NESTED_VOLATILE}
    if isinstance(v, list):
        return [_strip(x) for x in v]
    return v


def normalise(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: _strip(v) for k, v in summary.items() if k not in VOLATILE}


def run_case(name: str, out: Path) -> dict[str, Any]:
    argv = list(CASES[name])
    if "NOISE" in argv:
        noise = out.parent / f"{name}-noise.toml"
        noise.parent.mkdir(parents=True, exist_ok=True)
        noise.write_text(NOISE_TOML)
        argv[argv.index("NOISE")] = str(noise)
    cmd = [sys.executable, "-m", "launcher.cli", *argv, "--out", str(out), "--quiet",
           "--no-record"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"{name}: exit {p.returncode}: {p.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def main() -> int:
    import tempfile

    GOLDEN.mkdir(exist_ok=True)
    names = sys.argv[1:] or list(CASES)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            s = normalise(run_case(name, Path(tmp) / name))
            (GOLDEN / f"{name}.json").write_text(json.dumps(s, indent=1, sort_keys=True) + "\n")
            print(f"{name}: {s.get('mean_error_m')} {s.get('convergence_step')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
