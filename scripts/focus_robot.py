"""A layout (Rerun blueprint, .rbl) of a run's recording focused on another robot: the same
map, swarm panels and event log as the layout sent with the file, with the robot panels
(error, v and w, gains, BSO fitness) of robot ID instead of robot 1. Rerun 0.41's blueprints
have no selector a viewer user can switch, so this is the per-robot selector: one file per
robot looked at, opened beside the recording.

    python scripts/focus_robot.py RUN_DIR/run.rrd 17        # writes RUN_DIR/robot17.rbl
    rerun RUN_DIR/run.rrd RUN_DIR/robot17.rbl

In the viewer itself, the same is one edit: select a robot panel (its title) and change the
view's space origin in the selection panel, e.g. /robots/1/error to /robots/17/error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from world.recording import APP_ID, INBOXES_DEFAULT, blueprint  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", type=Path, help="the run's recording (run.rrd)")
    ap.add_argument("robot", type=int, help="the robot to show in the robot panels")
    ap.add_argument("--out", type=Path, default=None, help="default: robotID.rbl beside RRD")
    a = ap.parse_args(argv)
    if a.robot < 0:
        ap.error(f"robot {a.robot}: ids start at 0")
    if not a.rrd.is_file():
        ap.error(f"{a.rrd}: no such recording")
    out = a.out or a.rrd.with_name(f"robot{a.robot}.rbl")
    blueprint(list(INBOXES_DEFAULT), a.robot).save(APP_ID, str(out))
    print(f"wrote {out}: open it with  rerun {a.rrd} {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
