"""The Rerun recording of an in-process run, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from launcher.engine import RunConfig, run_inprocess


def series(path: Path, entity: str) -> tuple[np.ndarray, list[list[float]]]:
    from rerun.chunk import RrdReader

    steps, values = [], []
    for ch in RrdReader(str(path)).stream().filter(content=entity, has_timeline="step",
                                                     components="Scalars:scalars"):
        rb = ch.to_record_batch()
        steps.append(rb.column("step").to_numpy())
        values.extend(rb.column("Scalars:scalars").to_pylist())
    t = np.concatenate(steps)
    order = np.argsort(t, kind="stable")
    return t[order], [values[i] for i in order]


def test_recording_holds_the_run(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    n, steps = 5, 300
    s = run_inprocess(RunConfig(n, steps, 1), tmp_path, record=True)
    rrd = tmp_path / "run.rrd"
    store = RrdReader(str(rrd)).stream().collect()
    paths = {c.entity_path for c in store.stream()}
    assert {"/world/robots", "/world/headings", "/world/follow", "/swarm/mean_error_m",
            "/swarm/min_separation_m", "/events", "/config"} <= paths
    for i in range(1, n):
        assert {f"/robots/{i}/cmd", f"/robots/{i}/error", f"/robots/{i}/gains"} <= paths
    t, _ = series(rrd, "/robots/1/cmd")
    assert t.tolist() == list(range(steps))  # every step on the step timeline
    t, err = series(rrd, "/swarm/mean_error_m")
    tail = [e[0] for k, e in zip(t, err, strict=True) if k >= steps - 100]
    assert math.isclose(float(np.mean(tail)), s["mean_error_m"], rel_tol=1e-12)
    _, sep = series(rrd, "/swarm/min_separation_m")
    assert math.isclose(min(x[0] for x in sep), s["min_separation_m"], rel_tol=0, abs_tol=0.02)
