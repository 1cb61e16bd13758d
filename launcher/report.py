"""The end-of-run console lines of `simulate` and `spawn`, from a run's summary.json dict.

One function, `summary_lines`, pure (a dict in, lines out), so both commands print the
same words: a formation run's V scores, a flocking run's flock scores (world.flockmetrics),
then warnings (late ticks, robots that stopped answering, an interrupted or salvaged run).
A number is never printed as None or "-": a missing one is said in words.
"""

from __future__ import annotations

from typing import Any

from world.metrics import CONVERGED_ERROR_M, TAIL_STEPS

TINY_M = 1e-6  # errors below this print as "< 1e-6 m" (float noise of a perfect V)
MAX_PROBLEMS = 3  # V problems listed before "and k more"


def fmt_m(x: float) -> str:
    """A length in metres with 3 significant digits, or "< 1e-6 m" below TINY_M."""
    return f"< {TINY_M:g} m" if abs(x) < TINY_M else f"{x:.3g} m"


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The lines to print at the end of a run (without newlines), results then warnings."""
    body = (_flocking_lines(summary) if summary.get("behaviour") == "flocking"
            else _formation_lines(summary))
    return [*body, *_speed_lines(summary), *warning_lines(summary)]


def _formation_lines(s: dict[str, Any]) -> list[str]:
    err = s.get("mean_error_m")
    lines = [f"mean error over the last {TAIL_STEPS} steps {fmt_m(err)}" if err is not None
             else f"mean error: no follower tracked a target in the last {TAIL_STEPS} steps"]
    lines.append(_convergence_line(s))
    lines.append(_separation_line(s.get("min_separation_m")))
    lines.append(_v_line(s))
    return lines + _stall_lines(s)


def _stall_lines(s: dict[str, Any]) -> list[str]:
    """A line naming the stalled robots (world.stallmetrics), none if there are none."""
    st = s.get("stalled") or {}
    robots = st.get("robots") or {}
    if not robots:
        return []
    why = []
    for rid, r in robots.items():
        how = [w for w, on in (("still off its slot", r.get("still")),
                               ("heading flipping", r.get("flipping"))) if on]
        why.append(f"{rid} ({', '.join(how)})")
    return [f"stalled over the last {st.get('window_s', 0):g} s: robot"
            f"{'s' if len(why) > 1 else ''} " + "; ".join(why)]


def _convergence_line(s: dict[str, Any]) -> str:
    conv = s.get("convergence_step")
    if conv is None:
        return (f"did not converge (the mean error did not stay below "
                f"{fmt_m(CONVERGED_ERROR_M)} to the end)")
    dt = s.get("dt_s")
    at = f" ({conv * dt:.1f} s)" if isinstance(dt, (int, float)) else ""
    return f"converged at step {conv}{at}"


def _separation_line(sep: float | None) -> str:
    if sep is None:
        return "min separation: n/a (fewer than two robots)"
    return f"min separation {fmt_m(sep)}"


def _v_line(s: dict[str, Any]) -> str:
    problems = list(s.get("v_problems") or []) + list(s.get("slot_problems") or [])
    if "valid_v" not in s:
        return "V: not judged (no final follow graph in the summary)"
    if s.get("valid_v") and not problems:
        return "valid V"
    if not problems:
        return "not a valid V"
    more = len(problems) - MAX_PROBLEMS
    tail = f"; and {more} more" if more > 0 else ""
    return "not a valid V: " + "; ".join(problems[:MAX_PROBLEMS]) + tail


def _flocking_lines(s: dict[str, Any]) -> list[str]:
    f = s.get("flocking") or {}
    lines = [_stat_line("order parameter", f.get("order_parameter_final"),
                        f.get("order_parameter_mean"), "mean", "1 = all headings aligned",
                        lambda x: f"{x:.3g}"),
             _stat_line("cohesion radius", f.get("cohesion_radius_m_final"),
                        f.get("cohesion_radius_m_max"), "max", "largest distance to the centroid",
                        fmt_m),
             _separation_line(s.get("min_separation_m")),
             _groups_line(f)]
    return lines


def _stat_line(name: str, end: float | None, run: float | None, run_word: str, meaning: str,
               fmt: Any) -> str:
    if end is None:
        return f"{name}: n/a (no robots at the end)"
    over = f", {run_word} {fmt(run)} over the run" if run is not None else ""
    return f"{name} {fmt(end)} at the end{over} ({meaning})"


def _groups_line(f: dict[str, Any]) -> str:
    groups = f.get("groups_final")
    if groups is None:
        return "groups: n/a (no flocking scores in the summary)"
    rng = f.get("sensing_range_m")
    within = f" (robots within {rng:g} m linked)" if rng is not None else ""
    head = "one group at the end" if groups == 1 else f"{groups} groups at the end"
    frag = f.get("fragmented_steps")
    return head + within + ("" if frag is None else f", split in {frag} steps of the run")


def _speed_lines(s: dict[str, Any]) -> list[str]:
    sps = (s.get("timing") or {}).get("steps_per_s")
    steps = s.get("steps")
    if not isinstance(sps, (int, float)) or steps is None:
        return []
    unit = "ticks/s" if s.get("mode") == "distributed" else "steps/s"
    return [f"{steps} steps, {sps:.0f} {unit}"]


def warning_lines(s: dict[str, Any]) -> list[str]:
    """Warnings: late ticks, missed outboxes, dead robots, an interrupted or salvaged run."""
    out = []
    m = s.get("messages") or {}
    clock = str(s.get("clock", ""))
    late, missed, steps = m.get("late_ticks", 0), m.get("missed", 0), s.get("steps")
    if late and clock.startswith("realtime"):
        of = f" of {steps}" if steps is not None else ""
        out.append(f"warning: {late}{of} ticks were late (a robot's command missed its tick "
                   f"at {clock.removeprefix('realtime ')}); the run was not real-time")
    if missed:
        out.append(f"warning: robots missed {missed} outbox(es) over {late} tick(s): "
                   "some robot stopped answering or answered late")
    out.extend(f"warning: {e}" for e in s.get("unexpected_exits") or [])
    if s.get("interrupted"):
        out.append(f"warning: interrupted after {steps} steps; the scores cover those only")
    if s.get("salvaged"):
        out.append(f"warning: the world process died; scores salvaged from the CSVs "
                   f"({s.get('steps', 0)} whole steps)")
    return out
