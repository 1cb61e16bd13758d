"""Rerun recording of a run (docs/recording.md).

Two halves. world/recframe.py (pure) turns what one tick produced into a `TickFrame` and
the event lines; `Recorder` buffers frames and logs them as columns (`send_columns`, one
call per entity for up to a few hundred steps: ~3 us a row instead of ~50 us a `log`
call), logging a piecewise-constant series (gains, BSO fitness, the leader) only where it
changes, then flushes the file at least once a second, so a killed run keeps all but its
last second. `close` writes the footer and then compacts the file as `rerun rrd optimize`
does (a few hundred large chunks instead of one per entity per flush, which the viewer
loads far faster: docs/recording.md), replacing it atomically: a kill during compaction
leaves the whole uncompacted file.

Both engines use both halves: the in-process engine directly, `launcher spawn` through the
recorder process (world/recorder.py), which rebuilds the same frames from the world's
`world/tick` messages; both recordings have the same entity paths. The swarm is logged as
batched arrays (one entity for all robots), so the viewer stays fast at 200 robots. rerun
is imported inside `Recorder` only, never by robot processes (it costs ~93 MiB: REFERENCE.md
section 6).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from world.recframe import (  # noqa: F401 - re-exported: the engines import them from here
    LEADER,
    LEFT,
    RIGHT,
    ROLE_NAMES,
    SILENT,
    STRAY,
    LeaderLog,
    MessageLog,
    TickFrame,
    changes,
    end_level,
    end_line,
    end_lines,
    fault_line,
    gaps,
    tick_frame,
)

APP_ID = "bso-swarm"
# map colours by role (recframe: LEADER, LEFT, RIGHT, STRAY, SILENT): leader black, wings
# blue and red, strays magenta (ringed), silent bodies orange (crossed)
ROLE_RGB = np.array([(10, 10, 10), (40, 110, 230), (220, 50, 50), (230, 0, 200),
                     (255, 140, 0)], dtype=np.uint8)
ROLE_RADIUS_UI = np.array([-9.0, -5.0, -5.0, -6.0, -6.0], dtype=np.float32)  # negative:
# UI points, so robots stay visible at any zoom (N = 201 spans ~60 m); the leader largest
STRAY_RING_M = 0.6  # radius of the ring drawn around a stray
CROSS_M = 0.5  # half the span of the cross drawn over a silent body
HEADING_ARROW_M = 0.5
TRAIL_STEPS = 300  # the map shows each robot's last 30 s of positions
ZOOM_STEPS = 300  # the zoomed error plot shows the last 30 s before the cursor
FOCUS_ROBOT = 1  # the follower whose inbox and plots the default layout shows
INBOXES_DEFAULT = (0, FOCUS_ROBOT)  # whose inbox lines are recorded unless told otherwise:
# every robot's would take ~60 % of the file (~15 MB per 1000 steps at N = 51)
FLUSH_EVERY_S = 1.0  # wall time between flushes to the file: what a SIGKILL can lose
MAX_BUFFER_STEPS = 250  # flush after this many buffered steps even within the second
ROBOT_BATCH_STEPS = 100  # the per-robot series go out in batches of this many steps,
ROBOT_EVERY_S = 10.0  # or after this long: what a SIGKILL can lose of them
COMPACT_TIMEOUT_S = 120.0  # `rerun rrd optimize` at the end (~1 s for 25 MB)
ERROR_NAMES = ["e_x (m)", "e_y (m)", "e_theta (rad)", "|e| (m)"]
CMD_NAMES = ["v (m/s)", "w (rad/s)"]
GAIN_NAMES = ["kxp", "kxi", "kxd", "kyp", "kyi", "kyd", "ktp", "kti", "ktd"]
FITNESS_NAMES = ["BSO best", "BSO mean"]
MESSAGE_NAMES = ["delivered", "late", "invalid"]
STEPWISE = ("gains", "fitness")  # per-robot series logged only where they change
GAPPED = ("error",)  # per-robot series whose NaN runs are logged by their first row only


def package_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("bso-swarm", "rerun-sdk", "eclipse-zenoh", "numpy", "msgpack"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def config_markdown(config: dict[str, Any]) -> str:
    """The run's configuration as the markdown document logged at `config` (static)."""
    lines = ["# Run configuration", ""]
    if "command_line" in config:
        lines += ["```", str(config["command_line"]), "```", ""]
    lines += ["| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(config.items())
              if k not in ("command_line", "versions")]
    lines += ["", "## Package versions", "", "| package | version |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in config.get("versions", {}).items()]
    lines += ["", "## As JSON", "", "```json", json.dumps(config, indent=1, default=str),
              "```"]
    return "\n".join(lines)


def blueprint(inboxes: list[int], focus: int) -> Any:
    """The layout the viewer opens on: the map (y up, as the world) on the left; on the
    right the swarm (error and separation; robots following nobody and the leader's id),
    the focus robot (its error over the last ZOOM_STEPS steps, where the steady state
    shows, and over the whole run; v and w; its gains and BSO fitness), and the event log.
    Only the focus robot's series are plotted, so the layout is the same at any N; another
    robot's are under /robots/<id> (drag one into a plot, or select it). The map shows the
    recorded inbox lines of the leader and the focus robot (the others recorded are
    hidden: toggle them in the blueprint panel)."""
    import rerun.blueprint as rrb

    def last(steps: int) -> Any:
        return rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
            "step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-steps),
            end=rrb.TimeRangeBoundary.cursor_relative()))

    overrides: dict[Any, Any] = {"world/trails": last(TRAIL_STEPS)}
    for i in inboxes:
        if i not in (0, focus):
            overrides[f"world/inbox/{i}"] = rrb.EntityBehavior(visible=False)
    world = rrb.Spatial2DView(origin="/", contents="/world/**", name="map (x right, y up, m)",
                              overrides=overrides)
    r = f"/robots/{focus}"
    legend = rrb.PlotLegend(corner="RightTop")
    swarm = rrb.Horizontal(
        rrb.TimeSeriesView(origin="/swarm", name="swarm: mean error, min separation (m)",
                           contents=["/swarm/mean_error_m", "/swarm/min_separation_m"],
                           plot_legend=legend),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="/swarm", name="following nobody, leader id",
                               contents=["/swarm/untracked", "/swarm/leader"],
                               plot_legend=legend),
            rrb.TimeSeriesView(origin="/swarm", name="messages per tick",
                               contents="/swarm/messages", plot_legend=legend),
            rrb.TimeSeriesView(origin="/swarm", name="ticks/s", contents="/swarm/ticks_per_s",
                               plot_legend=legend)))
    robot = rrb.Horizontal(
        rrb.Tabs(
            rrb.TimeSeriesView(origin=f"{r}/error", name=f"robot {focus} error, last "
                               f"{ZOOM_STEPS} steps", time_ranges=last(ZOOM_STEPS),
                               plot_legend=legend),
            rrb.TimeSeriesView(origin=f"{r}/error", name=f"robot {focus} error, whole run",
                               plot_legend=legend),
            rrb.TimeSeriesView(origin=f"{r}/cmd", name=f"robot {focus} v, w",
                               plot_legend=legend)),
        rrb.Tabs(
            rrb.TimeSeriesView(origin=f"{r}/gains", name=f"robot {focus} gains",
                               plot_legend=legend),
            rrb.TimeSeriesView(origin=f"{r}/fitness", name=f"robot {focus} BSO fitness",
                               plot_legend=legend)))
    log = rrb.Tabs(
        rrb.TextLogView(origin="/events", name="events", columns=rrb.TextLogColumns(
            timeline_columns=[rrb.encodings.TimelineColumn(t, visible=False)
                              for t in ("step", "sim_time")],
            text_log_columns=["loglevel", "body"])),
        rrb.TextDocumentView(origin="/config", name="configuration"))
    right = rrb.Vertical(swarm, robot, log, row_shares=[2, 3, 2])
    return rrb.Blueprint(rrb.Horizontal(world, right, column_shares=[11, 9]),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="step",
                                       play_state="following"))  # the time cursor at the
    # newest data, the last step once loaded, also when the viewer fetches the file itself
    # (launcher view --web), where it would otherwise start playing from step 0


class Recorder:
    """Writes one .rrd holding one recording; `add` a frame per tick, `close` at the end."""

    def __init__(self, path: Path, recording_id: str, config: dict[str, Any], n: int,
                 dt_s: float, route: Iterable[tuple[float, float]], sensor_range_m: float,
                 inboxes: Iterable[int] | None = INBOXES_DEFAULT, focus: int = FOCUS_ROBOT,
                 compact: bool = True) -> None:
        """`inboxes`: the robots whose inbox lines are recorded (None: every robot);
        `compact`: compact the file as it closes."""
        import rerun as rr

        self.rr = rr
        self.path, self.compact = Path(path), compact
        self.n, self.dt = n, dt_s
        self.inboxes = sorted({i for i in (range(n) if inboxes is None else inboxes)
                               if 0 <= i < n})
        self.route = np.asarray(list(route), dtype=float).reshape(-1, 2)
        self.sensor_range_m = sensor_range_m
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        self.rec.save(str(path), default_blueprint=blueprint(self.inboxes, min(focus, n - 1)))
        self.rec.log("config", rr.TextDocument(config_markdown(config),
                                               media_type=rr.MediaType.MARKDOWN), static=True)
        self._static_series()
        self.buf: list[TickFrame] = []
        self.robot_buf: list[TickFrame] = []  # sent to the map, not yet to the robot series
        self.last_robots = time.monotonic()
        self.leader_buf: list[float] = []  # the LeaderLog's leader at each buffered frame
        self.leaders = LeaderLog()
        self.messages = MessageLog()
        self.faults_logged: set[tuple[Any, ...]] = set()  # each fault event is logged once
        self.inbox_drawn = np.zeros(n, dtype=bool)  # the last row sent has lines
        self.last_row: dict[str, np.ndarray] = {}  # stepwise series: the row logged last
        self.gap: dict[str, bool] = {}  # gapped series: the row logged last was a gap
        self.last_step = 0
        self.frames = 0
        self.last_flush = time.monotonic()
        self.compaction: dict[str, Any] | None = None  # what `close` did: chunks, bytes, s
        # a user controller's numbers (broadcast/NAME, telemetry/NAME) per (robot, name):
        # steps and values not yet sent (docs/controllers.md)
        self.user_buf: dict[tuple[int, str], tuple[list[int], list[float]]] = {}

    def _static_series(self) -> None:
        rr, log = self.rr, self.rec.log
        log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)  # y up on screen
        log("world/robots", rr.Points2D.from_fields(labels=[str(i) for i in range(self.n)],
                                                    show_labels=True), static=True)
        log("world/trails", rr.Points2D.from_fields(radii=0.03, colors=(120, 120, 120)),
            static=True)
        log("world/headings", rr.Arrows2D.from_fields(colors=(60, 60, 60)), static=True)
        log("world/follow", rr.Arrows2D.from_fields(colors=(0, 160, 90)), static=True)
        log("world/leader_range", rr.Ellipses2D.from_fields(
            half_sizes=[(self.sensor_range_m, self.sensor_range_m)], colors=(20, 20, 20)),
            static=True)
        log("world/strays", rr.Ellipses2D.from_fields(colors=tuple(ROLE_RGB[STRAY]),
            line_radii=rr.Radius.ui_points(2.0)), static=True)
        log("world/silent", rr.LineStrips2D.from_fields(colors=(120, 60, 0),
                                                        radii=rr.Radius.ui_points(2.0)),
            static=True)
        for i in self.inboxes:
            log(f"world/inbox/{i}", rr.LineStrips2D.from_fields(colors=(160, 60, 200)),
                static=True)
        for i in range(self.n):
            for name, names in (("error", ERROR_NAMES), ("cmd", CMD_NAMES),
                                ("gains", GAIN_NAMES), ("fitness", FITNESS_NAMES)):
                log(f"robots/{i}/{name}", rr.SeriesLines(names=names), static=True)
        log("swarm/messages", rr.SeriesLines(names=MESSAGE_NAMES), static=True)
        for name, label in (("mean_error_m", "mean |e| (m)"),
                            ("min_separation_m", "min separation (m)"),
                            ("untracked", "robots following nobody"),
                            ("leader", "leader id"), ("ticks_per_s", "ticks/s")):
            log(f"swarm/{name}", rr.SeriesLines(names=[label]), static=True)

    def _time(self, step: int) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=step * self.dt)

    def event(self, text: str, step: int | None = None, level: str = "INFO") -> None:
        """One line in the `events` log at `step` (default: the latest step recorded).
        Faults (`fault`), changes of leader (`LeaderLog`), late or invalid messages
        (`MessageLog`) and process changes go through here."""
        k = self.last_step if step is None else step
        self._time(k)
        self.rec.log("events", self.rr.TextLog(event_text(k, text), level=level))

    def fault(self, ev: dict[str, Any]) -> bool:
        """Log a fault event at its step, once: the same event may come as a world status
        and again in summary.json's `events`. False if `ev` is not a fault event."""
        line = fault_line(ev)
        if line is None:
            return False
        key = (ev["step"], ev["kind"], str(ev.get("fault")), str(ev["ids"]))
        if key not in self.faults_logged:
            self.faults_logged.add(key)
            self.event(line[0], line[1], line[2])
        return True

    def events_from_summary(self, summary: dict[str, Any]) -> None:
        """Log summary.json's `events` list, if it has one ({"tick" or "step", ...}); fault
        events already logged as they happened are not logged again."""
        for ev in summary.get("events") or []:
            if not isinstance(ev, dict) or self.fault(ev):
                continue
            step = ev.get("tick", ev.get("step"))
            text = ev.get("text") or ", ".join(f"{k} {v}" for k, v in ev.items()
                                               if k not in ("tick", "step"))
            self.event(str(text), step if isinstance(step, int) else None,
                       str(ev.get("level", "INFO")))

    def add(self, frame: TickFrame) -> None:
        if self.frames == 0:
            self._route(frame)
        self.buf.append(frame)
        self.frames += 1
        self.last_step = max(self.last_step, frame.step)
        for log in (self.leaders, self.messages):
            change = log.update(frame)
            if change is not None:
                self.event(change[0], change[2], change[1])
        self.leader_buf.append(self.leaders.leader())
        if len(self.buf) >= MAX_BUFFER_STEPS or \
                time.monotonic() - self.last_flush >= FLUSH_EVERY_S:
            self.flush()

    def user_values(self, step: int, values: dict[int, dict[str, float]]) -> None:
        """A user controller's numbers at `step` (wire.messages.user_values): each one a
        per-robot series robots/<i>/<broadcast|telemetry>/<name>, sent with the robots'."""
        for i, vals in values.items():
            for name, v in vals.items():
                steps, vs = self.user_buf.setdefault((i, name), ([], []))
                steps.append(step)
                vs.append(v)

    def _send_user(self) -> None:
        S = self.rr.Scalars.columns
        for (i, name), (steps, vs) in sorted(self.user_buf.items()):
            self._cols(f"robots/{i}/{name}", np.array(steps, dtype=np.int64), S(scalars=vs))
        self.user_buf = {}

    def _route(self, frame: TickFrame) -> None:
        """The leader's route, in world coordinates from the leader's first pose."""
        leaders = np.flatnonzero(frame.role == LEADER)
        start = frame.poses[int(leaders[0]) if len(leaders) else 0, :2]
        self._time(frame.step)
        self.rec.log("world/route", self.rr.LineStrips2D([start + self.route],
                                                         colors=(230, 180, 0), radii=0.04))

    def flush(self, robots: bool = False) -> None:
        """Send the buffered frames as columns and flush the file. The per-robot series
        (4 entities a robot) wait for ROBOT_BATCH_STEPS steps or ROBOT_EVERY_S seconds
        (or `robots`): sent every second, a slow run (N = 201: ~6 ticks/s) would make one
        small chunk per robot series per second, mostly chunk overhead."""
        if self.buf:
            self._send(self.buf)
            self.robot_buf += self.buf
            self.buf, self.leader_buf = [], []
        now = time.monotonic()
        if self.robot_buf and (robots or len(self.robot_buf) >= ROBOT_BATCH_STEPS
                               or now - self.last_robots >= ROBOT_EVERY_S):
            frames = self.robot_buf
            self._send_robots(frames, np.array([f.step for f in frames], dtype=np.int64))
            self._send_user()
            self.robot_buf, self.last_robots = [], now
        self.rec.flush(timeout_sec=10.0)
        self.last_flush = time.monotonic()

    def _send(self, frames: list[TickFrame]) -> None:
        rr = self.rr
        steps = np.array([f.step for f in frames], dtype=np.int64)
        T, n = len(frames), self.n
        poses = np.stack([f.poses for f in frames])  # (T, N, 3)
        xy = poses[:, :, :2].reshape(-1, 2)
        each = [n] * T
        role = np.stack([f.role for f in frames]).reshape(-1)
        self._cols("world/robots", steps, rr.Points2D.columns(
            positions=xy, colors=ROLE_RGB[role], radii=ROLE_RADIUS_UI[role]).partition(each))
        self._cols("world/trails", steps, rr.Points2D.columns(positions=xy).partition(each))
        heading = HEADING_ARROW_M * np.stack([np.cos(poses[:, :, 2]), np.sin(poses[:, :, 2])],
                                             axis=-1).reshape(-1, 2)
        self._cols("world/headings", steps, rr.Arrows2D.columns(
            origins=xy, vectors=heading).partition(each))
        self._send_follow(frames, steps)
        self._send_marks(frames, steps)
        self._send_inboxes(frames, steps)
        self._send_swarm(frames, steps)

    def _cols(self, entity: str, steps: np.ndarray, columns: Any) -> None:
        rr = self.rr
        self.rec.send_columns(entity, indexes=[
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("sim_time", duration=steps * self.dt)], columns=columns)

    def _send_follow(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        origins, vectors, lengths, centers, lead_len = [], [], [], [], []
        for f in frames:
            idx = np.flatnonzero(f.target >= 0)
            origins.append(f.poses[idx, :2])
            vectors.append(f.poses[f.target[idx], :2] - f.poses[idx, :2])
            lengths.append(len(idx))
            lead = np.flatnonzero(f.role == LEADER)[:1]
            centers.append(f.poses[lead, :2])
            lead_len.append(len(lead))
        rr = self.rr
        self._cols("world/follow", steps, rr.Arrows2D.columns(
            origins=np.concatenate(origins), vectors=np.concatenate(vectors)).partition(lengths))
        self._cols("world/leader_range", steps, rr.Ellipses2D.columns(
            centers=np.concatenate(centers)).partition(lead_len))

    def _send_marks(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        """world/strays: a ring around each robot following nobody; world/silent: a cross
        over each robot whose outbox is missing (crashed, paused, late): its body."""
        rings, ring_len, crosses, cross_len = [], [], [], []
        arms = CROSS_M * np.array([[[-1, -1], [1, 1]], [[-1, 1], [1, -1]]])  # (2, 2, 2)
        for f in frames:
            stray = f.poses[f.role == STRAY, :2]  # half_sizes per ring: they set the count
            rings.append(stray)
            ring_len.append(len(stray))
            dead = f.poses[f.role == SILENT, :2]
            crosses.append((dead[:, None, None, :] + arms[None]).reshape(-1, 2, 2))
            cross_len.append(2 * len(dead))
        rr = self.rr
        centers = np.concatenate(rings)
        self._cols("world/strays", steps, rr.Ellipses2D.columns(
            centers=centers, half_sizes=np.full_like(centers, STRAY_RING_M)).partition(ring_len))
        self._cols("world/silent", steps, rr.LineStrips2D.columns(
            strips=np.concatenate(crosses)).partition(cross_len))

    def _send_inboxes(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        """world/inbox/<i>: a line from robot i to each robot its inbox detected."""
        for i in self.inboxes:
            strips, lengths = [], []
            for f in frames:
                js = f.inbox[i] if i < len(f.inbox) else []
                seg = np.empty((len(js), 2, 2))
                seg[:, 0] = f.poses[i, :2]
                seg[:, 1] = f.poses[js, :2] if js else np.empty((0, 2))
                strips.append(seg)
                lengths.append(len(js))
            if sum(lengths) == 0 and not self.inbox_drawn[i] and self.frames > len(frames):
                continue  # still nothing to draw: the empty row sent before holds
            self.inbox_drawn[i] = lengths[-1] > 0
            self._cols(f"world/inbox/{i}", steps, self.rr.LineStrips2D.columns(
                strips=np.concatenate(strips)).partition(lengths))

    def _stepwise(self, entity: str, steps: np.ndarray, values: np.ndarray) -> None:
        """Log a piecewise-constant series only where it changes (recframe.changes)."""
        keep = changes(values, self.last_row.get(entity))
        self.last_row[entity] = values[-1]
        self._cols(entity, steps[keep], self.rr.Scalars.columns(scalars=values[keep]))

    def _send_swarm(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        S = self.rr.Scalars.columns
        self._cols("swarm/mean_error_m", steps, S(scalars=[f.mean_error_m for f in frames]))
        self._cols("swarm/min_separation_m", steps,
                   S(scalars=[f.min_separation_m for f in frames]))
        self._stepwise("swarm/untracked", steps,
                       np.array([[f.untracked] for f in frames], dtype=float))
        self._stepwise("swarm/leader", steps, np.array(self.leader_buf, dtype=float)[:, None])
        self._cols("swarm/messages", steps,
                   S(scalars=np.array([f.messages for f in frames], dtype=float)))
        self._cols("swarm/ticks_per_s", steps, S(scalars=[f.ticks_per_s for f in frames]))

    def _send_robots(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        answered = np.stack([f.answered for f in frames])  # (T, N)
        leading = np.stack([f.role for f in frames]) == LEADER
        series = {"error": np.stack([f.error for f in frames]),
                  "cmd": np.stack([f.cmd for f in frames]),
                  "gains": np.stack([f.gains for f in frames]),
                  "fitness": np.stack([f.fitness for f in frames])}
        S = self.rr.Scalars.columns
        for i in range(self.n):
            rows = answered[:, i]
            if not rows.any():
                continue
            for name, values in series.items():
                v = values[rows, i]
                if np.isnan(v).all() and leading[rows, i].all():
                    continue  # a leader has no error, gains or fitness
                entity = f"robots/{i}/{name}"
                if name in STEPWISE:
                    self._stepwise(entity, steps[rows], v)
                elif name in GAPPED:
                    keep = gaps(v, bool(self.gap.get(entity, False)))
                    self.gap[entity] = bool(np.isnan(v[-1]).all())
                    self._cols(entity, steps[rows][keep], S(scalars=v[keep]))
                else:
                    self._cols(entity, steps[rows], S(scalars=v))

    def close(self, text: str, summary: dict[str, Any] | None = None) -> None:
        """Last frames, the summary's events, the lines explaining the end and the end
        line (WARN or ERROR when the run went wrong); write the footer, then compact."""
        self.flush(robots=True)
        level = "INFO"
        if summary is not None:
            self.events_from_summary(summary)
            for line, lvl in end_lines(summary):
                self.event(line, level=lvl)
            level = end_level(summary)
        self.event(text, level=level)
        self.rec.flush(timeout_sec=10.0)
        self.rec.disconnect()
        if self.compact:
            self.compaction = compact(self.path)


def event_text(step: int, text: str) -> str:
    """An event line as logged: its step first, in the text itself (the viewer sizes a
    step column to the first rows it shows and cuts off longer steps)."""
    return f"#{step}  {text}"


def rerun_binary() -> str:
    """The `rerun` command-line tool shipped with rerun-sdk (rerun_cli/rerun)."""
    import rerun_cli  # type: ignore[import-untyped]

    exe = Path(rerun_cli.__file__).parent / "rerun"
    return str(exe) if exe.exists() else "rerun"


def compact(path: Path, timeout_s: float = COMPACT_TIMEOUT_S) -> dict[str, Any]:
    """Compact a closed .rrd in place as `rerun rrd optimize` does (chunks of the size the
    viewer wants), through a temporary file and an atomic rename: a kill during it leaves
    the whole original. On failure the original stays and the reason is returned."""
    tmp = path.with_name(path.name + ".compacting")
    t0 = time.monotonic()
    before = path.stat().st_size
    try:
        p = subprocess.run([rerun_binary(), "rrd", "optimize", str(path), "-o", str(tmp)],
                           capture_output=True, text=True, timeout=timeout_s)
        if p.returncode != 0 or not tmp.exists():
            raise RuntimeError((p.stderr or p.stdout).strip()[-300:])
        os.replace(tmp, path)
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        tmp.unlink(missing_ok=True)
        print(f"recording: compaction of {path} failed, left as written: {exc}",
              file=sys.stderr)
        return {"ok": False, "reason": str(exc)}
    return {"ok": True, "bytes_before": before, "bytes_after": path.stat().st_size,
            "seconds": time.monotonic() - t0}


def recording_config(spec: Any, mode: str, command_line: str | None,
                     **extra: Any) -> dict[str, Any]:
    """The run configuration a recording shows, from the run spec (both engines)."""
    from model.geometry import L_D_M
    from world.sensing import SENSOR_RANGE_M

    ib = spec.record.inboxes
    conf: dict[str, Any] = {"mode": mode, **spec.describe(), "clock": spec.clock.name,
                            "l_d_m": L_D_M, "sensor_range_m": SENSOR_RANGE_M,
                            "command_line": command_line or "(library)",
                            "recorded_inboxes": "all" if ib is None else list(ib), **extra,
                            "versions": package_versions()}
    if spec.control.fixed_gains is not None:
        conf["fixed_gains"] = list(spec.control.fixed_gains)
    if spec.faults:
        conf["faults"] = spec.faults.describe()
    return conf


def command_line() -> str:
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])
