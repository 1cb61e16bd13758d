"""In-process engine speed: timing.steps_per_s at N = 21 and 51 (1000 steps, seed 1).

Writes docs/speed.md. Target: N = 51, 1000 steps in under 20 s on 2 cores.

    python scripts/speed.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from launcher.engine import run_inprocess
from model.spec import spec_for


def main() -> int:
    rows = []
    for n in (21, 51):
        s = run_inprocess(spec_for(n, 1000, 1), None)
        t = s["timing"]
        rows.append((n, t["steps_per_s"], t["wall_s"]))
        print(f"N={n}: {t['steps_per_s']:.1f} steps/s, 1000 steps in {t['wall_s']:.1f} s",
              flush=True)
    lines = ["# In-process engine speed", "",
             "`python scripts/speed.py`: `launcher simulate` engine, 1000 steps, seed 1, "
             "BSO tuning, one process (the machine is described in docs/performance.md).", "",
             "| N | steps/s | 1000 steps (s) |", "|---|---|---|"]
    lines += [f"| {n} | {sps:.1f} | {wall:.1f} |" for n, sps, wall in rows]
    lines += ["", "Target: N = 51, 1000 steps in under 20 s.", ""]
    Path("docs/speed.md").write_text("\n".join(lines))
    Path("docs/speed.json").write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
