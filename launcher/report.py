"""End-of-run console lines (placeholder until the report module lands)."""

from __future__ import annotations

from typing import Any


def summary_lines(summary: dict[str, Any]) -> list[str]:
    err = summary.get("mean_error_m")
    sep = summary.get("min_separation_m")
    unit = "ticks/s" if summary.get("mode") == "distributed" else "steps/s"
    return [f"mean error {'n/a' if err is None else f'{err:.3g}'} m, convergence step "
            f"{summary.get('convergence_step')}, min separation "
            f"{'n/a' if sep is None else f'{sep:.3f}'} m, valid V {summary.get('valid_v')}, "
            f"{summary['timing']['steps_per_s']:.0f} {unit}"]
