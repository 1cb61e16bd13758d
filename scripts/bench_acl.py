"""Cost of the bus's access control: lockstep ticks/s of `launcher spawn` with the router's
ACL on (the default) and off (BSO_BUS_ACL=off, logins stay on), interleaved in one run, at
each N; prints a table and writes docs/security_bench.json (docs/security.md quotes it).

    python scripts/bench_acl.py [--sizes 21,201] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

STEPS = {21: 600, 201: 100}


def run(n: int, steps: int, acl: bool) -> float:
    env = {**os.environ, **({} if acl else {"BSO_BUS_ACL": "off"})}
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-m", "launcher.cli", "spawn", "--n", str(n),
                            "--steps", str(steps), "--out", tmp, "--quiet", "--no-record"],
                           env=env, capture_output=True, text=True, timeout=900)
        if p.returncode != 0:
            raise RuntimeError(f"spawn n={n} acl={acl}: {p.stderr.strip()[-300:]}")
        return float(json.loads((Path(tmp) / "summary.json").read_text())["timing"]
                     ["steps_per_s"])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="21,201")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    a = ap.parse_args()
    rows = []
    for n in (int(x) for x in a.sizes.split(",")):
        steps = STEPS.get(n, 200)
        on, off = [], []
        for _ in range(a.rounds):  # interleaved: on, off, on, off, ...
            on.append(run(n, steps, True))
            off.append(run(n, steps, False))
        ratio = statistics.median(on) / statistics.median(off)
        rows.append({"n": n, "steps": steps, "acl_on": on, "acl_off": off, "ratio": ratio})
        print(f"N = {n}: ACL on {[round(x) for x in on]} ticks/s, off "
              f"{[round(x) for x in off]}; median on / off {ratio:.3f}", flush=True)
    (a.out / "security_bench.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
