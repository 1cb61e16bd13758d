"""Rerun recording of a run (first part of docs/recording.md's design).

`Recorder` takes what a tick produced (ground-truth poses, the outboxes robots sent) and logs
it as batched arrays on the `step` and `sim_time` timelines: one entity for all robots, so the
viewer stays fast at 100+ robots. rerun is imported here only, never by robot processes
(importing it costs ~93 MiB: REFERENCE.md section 6).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

ROLE_COLOURS = {"leader": (20, 20, 20), 1: (40, 110, 230), -1: (220, 50, 50), 0: (150, 150, 150)}
FLUSH_EVERY_STEPS = 50


class Recorder:
    def __init__(self, path: Path, recording_id: str, config: dict[str, Any]) -> None:
        import rerun as rr
        import rerun.blueprint as rrb

        self.rr = rr
        self.rec = rr.RecordingStream("bso-swarm", recording_id=recording_id)
        bp = rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial2DView(origin="/world", name="map"),
            rrb.Vertical(rrb.TimeSeriesView(origin="/swarm", name="swarm"),
                         rrb.TimeSeriesView(origin="/robots", name="robots"),
                         rrb.TextLogView(origin="/events", name="events")),
            column_shares=[3, 2]))
        self.rec.save(str(path), default_blueprint=bp)
        lines = "\n".join(f"- {k}: {v}" for k, v in sorted(config.items()))
        self.rec.log("config", rr.TextDocument(f"# run configuration\n\n{lines}",
                                               media_type=rr.MediaType.MARKDOWN), static=True)
        self.dt = float(config.get("dt_s", 0.1))

    def event(self, step: int, text: str) -> None:
        self._time(step)
        self.rec.log("events", self.rr.TextLog(text, level=self.rr.TextLogLevel.INFO))

    def _time(self, step: int) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=step * self.dt)

    def tick(self, step: int, poses: np.ndarray, outs: dict[int, dict[str, Any]],
             mean_err: float, min_sep: float) -> None:
        rr, rec = self.rr, self.rec
        self._time(step)
        ids = list(range(len(poses)))
        colours = []
        for i in ids:
            bc = outs.get(i, {}).get("bc")
            key = "leader" if bc is not None and bc["role"] == "leader" else (
                bc["side"] if bc is not None else 0)
            colours.append(ROLE_COLOURS[key])
        rec.log("world/robots", rr.Points2D(poses[:, :2], colors=colours, radii=0.15,
                                            labels=[str(i) for i in ids]))
        rec.log("world/headings", rr.Arrows2D(
            origins=poses[:, :2], vectors=0.4 * np.c_[np.cos(poses[:, 2]), np.sin(poses[:, 2])]))
        origins, vectors = [], []
        for i, out in outs.items():
            t = out["bc"]["target"]
            if 0 <= t < len(poses):
                origins.append(poses[i, :2])
                vectors.append(poses[t, :2] - poses[i, :2])
        if origins:
            rec.log("world/follow", rr.Arrows2D(origins=origins, vectors=vectors))
        if math.isfinite(mean_err):
            rec.log("swarm/mean_error_m", rr.Scalars(mean_err))
        if math.isfinite(min_sep):
            rec.log("swarm/min_separation_m", rr.Scalars(min_sep))
        for i, out in outs.items():
            tel = out["tel"]
            if tel["e"] is not None:
                ex, ey, eth = tel["e"]
                rec.log(f"robots/{i}/error", rr.Scalars([ex, ey, eth, math.hypot(ex, ey)]))
            rec.log(f"robots/{i}/cmd", rr.Scalars(out["cmd"]))
            if tel["gains"] is not None:
                rec.log(f"robots/{i}/gains", rr.Scalars(tel["gains"]))
        if step % FLUSH_EVERY_STEPS == 0:
            rec.flush(timeout_sec=10.0)

    def close(self, step: int, summary_line: str) -> None:
        self.event(step, summary_line)
        self.rec.flush(timeout_sec=10.0)
        self.rec.disconnect()
