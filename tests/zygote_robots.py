"""Robots of a run on one host, forked from the zygote as `launcher spawn` forks them (for
1000 robots `launcher robots`, one interpreter each, needs too much memory):

    python tests/zygote_robots.py --run R --connect EP --spec FILE --ids 0-249 [--insecure]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from launcher.cli import _ids  # noqa: E402
from launcher.spawn import Zygote  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--spec", required=True)
    p.add_argument("--ids", type=_ids, required=True)
    a = p.parse_args()
    zy = Zygote({**os.environ, "PYTHONUNBUFFERED": "1"})
    for i in a.ids:
        zy.spawn(i, ["--id", str(i), "--spec", a.spec, "--run", a.run, "--connect", a.connect,
                     "--idle-timeout", "1200"])  # the world waits for the last robot up
    procs = zy.collect(len(a.ids), timeout=120)
    bad = [(i, p.wait()) for i, p in sorted(procs.items())]
    bad = [(i, c) for i, c in bad if c != 0]
    for i, c in bad:
        print(f"robot {i} ended with {c}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
