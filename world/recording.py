"""Rerun recording of a run (docs/recording.md).

Two halves. `tick_frame` (pure) turns what one tick produced -- ground-truth poses, the
outboxes integrated, who was in whose inbox, message counters -- into arrays. `Recorder`
buffers frames and logs them as columns (`send_columns`, one call per entity for up to a
few hundred steps: ~3 us a row instead of ~50 us a `log` call), then flushes the file, at
least once a second, so a killed run keeps all but its last second.

Both engines use both halves: the in-process engine directly, `launcher spawn` through the
recorder process (world/recorder.py), which rebuilds the same frames from the world's
`world/tick` messages; both recordings have the same entity paths. The swarm is logged as
batched arrays (one entity for all robots), so the viewer stays fast at 100+ robots. rerun
is imported inside `Recorder` only, never by robot processes (it costs ~93 MiB: REFERENCE.md
section 6).
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from world import metrics
from world.sensing import min_separation

APP_ID = "bso-swarm"
LEADER, LEFT, RIGHT, NO_SIDE, SILENT = range(5)  # colour classes of a robot at a tick
ROLE_NAMES = ("leader", "left wing", "right wing", "no side", "silent (no outbox)")
ROLE_RGB = np.array([(20, 20, 20), (40, 110, 230), (220, 50, 50), (150, 150, 150),
                     (255, 150, 0)], dtype=np.uint8)
ROBOT_RADIUS_M = 0.15  # drawn size of a robot on the map
HEADING_ARROW_M = 0.4
TRAIL_STEPS = 300  # the map shows each robot's last 30 s of positions
FOCUS_ROBOT = 1  # the follower whose inbox and plots the default layout shows
INBOXES_DEFAULT = (0, FOCUS_ROBOT)  # whose inbox lines are recorded unless told otherwise:
# every robot's would take ~60 % of the file (~15 MB per 1000 steps at N = 51)
FLUSH_EVERY_S = 1.0  # wall time between flushes to the file: what a SIGKILL can lose
MAX_BUFFER_STEPS = 250  # flush after this many buffered steps even within the second
ERROR_NAMES = ["e_x (m)", "e_y (m)", "e_theta (rad)", "|e| (m)"]
CMD_NAMES = ["v (m/s)", "w (rad/s)"]
GAIN_NAMES = ["kxp", "kxi", "kxd", "kyp", "kyi", "kyd", "ktp", "kti", "ktd"]
FITNESS_NAMES = ["BSO best", "BSO mean"]
MESSAGE_NAMES = ["delivered", "late", "invalid"]


@dataclass(frozen=True)
class TickFrame:
    """What the recording shows of one tick; arrays indexed by robot id (N rows)."""

    step: int
    poses: np.ndarray  # (N, 3) ground truth x m, y m, theta rad, before the tick's move
    role: np.ndarray  # (N,) LEADER, LEFT, RIGHT, NO_SIDE or SILENT
    target: np.ndarray  # (N,) id followed, -1 none
    answered: np.ndarray  # (N,) bool: an outbox of this robot was integrated at this tick
    error: np.ndarray  # (N, 4) true e_x, e_y, e_theta, |e|; NaN when not tracking
    cmd: np.ndarray  # (N, 2) v m/s, w rad/s as sent
    gains: np.ndarray  # (N, 9) in use; NaN when none
    fitness: np.ndarray  # (N, 2) BSO best and mean fitness; NaN when none
    inbox: list[list[int]]  # per robot: the ids whose broadcast its inbox of this tick carried
    mean_error_m: float  # over the followers that track someone; NaN if none (swarm.csv)
    min_separation_m: float
    untracked: int
    messages: tuple[int, int, int]  # delivered, late, invalid during this tick
    ticks_per_s: float  # wall-clock rate of the last few ticks; NaN if unknown
    epoch: np.ndarray  # (N,) leadership epoch held or relayed by an answering robot, -1 else


def tick_frame(step: int, poses: np.ndarray, rows: np.ndarray, inbox: list[list[int]],
               l_d_m: float, messages: tuple[int, int, int], ticks_per_s: float = math.nan,
               present: np.ndarray | None = None) -> TickFrame:
    """The frame of tick `step`: poses before the move; `rows`, the outboxes integrated at
    it (wire.messages.outbox_rows: id, leader, side, target, v, w, 9 gains, fbest, fmean,
    epoch).

    True errors are scored exactly as world.runlog.RunLog scores them (eq. 5 on ground
    truth, for the target and wing each follower reports), so the recording agrees with
    summary.json and swarm.csv. Raises TypeError/ValueError/IndexError on malformed rows."""
    n = len(poses)
    role = np.full(n, SILENT, dtype=np.int64)
    target = np.full(n, -1, dtype=np.int64)
    answered = np.zeros(n, dtype=bool)
    error = np.full((n, 4), math.nan)
    cmd = np.full((n, 2), math.nan)
    gains = np.full((n, 9), math.nan)
    fitness = np.full((n, 2), math.nan)
    epoch = np.full(n, -1, dtype=np.int64)
    ids = rows[:, 0].astype(np.int64)
    answered[ids] = True
    epoch[ids] = rows[:, 17]
    cmd[ids], gains[ids], fitness[ids] = rows[:, 4:6], rows[:, 6:15], rows[:, 15:17]
    errs = []
    untracked = 0
    pl = np.asarray(poses).tolist()  # tuples of floats: ~3x faster to index than the array
    for i, leader, side, tgt in zip(ids.tolist(), rows[:, 1].tolist(), rows[:, 2].tolist(),
                                    rows[:, 3].astype(np.int64).tolist(), strict=True):
        if leader:
            role[i] = LEADER
            continue
        role[i] = LEFT if side == 1 else RIGHT if side == -1 else NO_SIDE
        if 0 <= tgt < n:
            target[i] = tgt
        if 0 <= tgt < n and side != 0:
            ex, ey, eth = metrics.true_error(pl, i, tgt, int(side), l_d_m)  # type: ignore[arg-type]
            error[i] = (ex, ey, eth, math.hypot(ex, ey))
            errs.append(math.hypot(ex, ey))
        else:
            untracked += 1
    return TickFrame(step, np.asarray(poses, dtype=float), role, target, answered, error,
                     cmd, gains, fitness, inbox, float(np.mean(errs)) if errs else math.nan,
                     min_separation(poses, present), untracked, messages, ticks_per_s, epoch)


LEADER_SILENT_TICKS = 5  # a leader missing from this many ticks' outboxes no longer leads
# (one late outbox in spawn must not log a change of leader)


class LeaderLog:
    """The `events` lines for changes of who leads (elections, split groups), from the
    frames alone: a robot leads while its outboxes say so; a silent one stops leading after
    LEADER_SILENT_TICKS ticks without an outbox (the line is then dated the step after its
    last one). Pure: `update` returns (text, level, step), if anything changed."""

    def __init__(self) -> None:
        self.last_seen: dict[int, int] = {}  # leader id -> step of its last leader outbox
        self.epoch: dict[int, int] = {}
        self.logged: tuple[tuple[int, int], ...] | None = None

    def update(self, f: TickFrame) -> tuple[str, str, int] | None:
        step = f.step
        silent = [i for i, k in self.last_seen.items() if f.step - k >= LEADER_SILENT_TICKS]
        if silent:
            step = max(self.last_seen[i] for i in silent) + 1
        for i in [*silent, *(i for i in self.last_seen if f.answered[i])]:  # or stepped down
            self.last_seen.pop(i, None)
        lead = np.flatnonzero(f.role == LEADER).tolist()  # role LEADER: it answered
        for i in lead:
            self.last_seen[i], self.epoch[i] = f.step, int(f.epoch[i])
        now = tuple(sorted((i, self.epoch[i]) for i in self.last_seen))
        if now == self.logged:
            return None
        first, self.logged = self.logged is None, now
        if lead or not silent:
            step = f.step
        if not now:
            return "no robot leads", "WARN", step
        text = "; ".join(f"robot {i} leads, epoch {e}" for i, e in now)
        return text, "INFO" if len(now) == 1 or first else "WARN", step


def fault_line(ev: Any) -> tuple[str, int | None, str] | None:
    """(text, step, level) of a fault event (world.faults: {step, kind, ids, detail, fault}),
    None if `ev` is not one (a world status comes from the bus: anyone may write there)."""
    from world.faults import describe_event

    if not isinstance(ev, dict) or not isinstance(ev.get("kind"), str) \
            or not isinstance(ev.get("step"), int) or not isinstance(ev.get("ids"), list) \
            or not isinstance(ev.get("detail"), dict):
        return None
    calm = ev["kind"] in ("resume", "restart") or ev["kind"].endswith("_end")
    return describe_event(ev), ev["step"], "INFO" if calm else "WARN"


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
    """The layout the viewer opens on: the map large on the left; the swarm error, the
    focus robot's error and gains, message counts and the event log on the right. The map
    shows the recorded inbox lines of the leader and the focus robot (the others recorded
    are hidden: toggle them in the blueprint panel)."""
    import rerun.blueprint as rrb

    trail = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        "step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-TRAIL_STEPS),
        end=rrb.TimeRangeBoundary.cursor_relative()))
    overrides: dict[Any, Any] = {"world/trails": trail}
    for i in inboxes:
        if i not in (0, focus):
            overrides[f"world/inbox/{i}"] = rrb.EntityBehavior(visible=False)
    world = rrb.Spatial2DView(origin="/world", name="map", overrides=overrides)
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="/swarm", name="swarm: mean error, min separation (m)",
                           contents=["/swarm/mean_error_m", "/swarm/min_separation_m"]),
        rrb.Tabs(
            rrb.TimeSeriesView(origin=f"/robots/{focus}/error", name=f"robot {focus} error"),
            rrb.TimeSeriesView(origin=f"/robots/{focus}/cmd", name=f"robot {focus} v, w"),
            rrb.TimeSeriesView(origin="/swarm", name="messages per tick",
                               contents="/swarm/messages"),
            rrb.TimeSeriesView(origin="/swarm", name="ticks/s", contents="/swarm/ticks_per_s"),
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(origin=f"/robots/{focus}/gains", name=f"robot {focus} gains"),
            rrb.TimeSeriesView(origin=f"/robots/{focus}/fitness",
                               name=f"robot {focus} BSO fitness"),
        ),
        rrb.Tabs(rrb.TextLogView(origin="/events", name="events"),
                 rrb.TextDocumentView(origin="/config", name="configuration")),
        row_shares=[2, 2, 2, 2])
    return rrb.Blueprint(rrb.Horizontal(world, plots, column_shares=[3, 2]),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="step"))


class Recorder:
    """Writes one .rrd holding one recording; `add` a frame per tick, `close` at the end."""

    def __init__(self, path: Path, recording_id: str, config: dict[str, Any], n: int,
                 dt_s: float, route: Iterable[tuple[float, float]], sensor_range_m: float,
                 inboxes: Iterable[int] | None = INBOXES_DEFAULT, focus: int = FOCUS_ROBOT) -> None:
        """`inboxes`: the robots whose inbox lines are recorded (None: every robot)."""
        import rerun as rr

        self.rr = rr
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
        self.leaders = LeaderLog()
        self.faults_logged: set[tuple[Any, ...]] = set()  # each fault event is logged once
        self.inbox_drawn = np.zeros(n, dtype=bool)  # the last row sent has lines
        self.last_step = 0
        self.frames = 0
        self.last_flush = time.monotonic()

    def _static_series(self) -> None:
        rr, log = self.rr, self.rec.log
        log("world/robots", rr.Points2D.from_fields(labels=[str(i) for i in range(self.n)],
                                                    radii=ROBOT_RADIUS_M), static=True)
        log("world/trails", rr.Points2D.from_fields(radii=0.03, colors=(120, 120, 120)),
            static=True)
        log("world/headings", rr.Arrows2D.from_fields(colors=(60, 60, 60)), static=True)
        log("world/follow", rr.Arrows2D.from_fields(colors=(0, 160, 90)), static=True)
        log("world/leader_range", rr.Ellipses2D.from_fields(
            half_sizes=[(self.sensor_range_m, self.sensor_range_m)], colors=(20, 20, 20)),
            static=True)
        for i in self.inboxes:
            log(f"world/inbox/{i}", rr.LineStrips2D.from_fields(colors=(160, 60, 200)),
                static=True)
        for i in range(self.n):
            for name, names in (("error", ERROR_NAMES), ("cmd", CMD_NAMES),
                                ("gains", GAIN_NAMES), ("fitness", FITNESS_NAMES)):
                log(f"robots/{i}/{name}", rr.SeriesLines(names=names), static=True)
        log("swarm/messages", rr.SeriesLines(names=MESSAGE_NAMES), static=True)
        for name in ("mean_error_m", "min_separation_m", "untracked", "ticks_per_s"):
            log(f"swarm/{name}", rr.SeriesLines(names=[name]), static=True)

    def _time(self, step: int) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=step * self.dt)

    def event(self, text: str, step: int | None = None, level: str = "INFO") -> None:
        """One line in the `events` log at `step` (default: the latest step recorded).
        Faults (`fault`), changes of leader (`LeaderLog`) and process changes go through
        here."""
        self._time(self.last_step if step is None else step)
        self.rec.log("events", self.rr.TextLog(text, level=level))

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
        change = self.leaders.update(frame)
        if change is not None:
            self.event(change[0], change[2], change[1])
        if len(self.buf) >= MAX_BUFFER_STEPS or \
                time.monotonic() - self.last_flush >= FLUSH_EVERY_S:
            self.flush()

    def _route(self, frame: TickFrame) -> None:
        """The leader's route, in world coordinates from the leader's first pose."""
        leaders = np.flatnonzero(frame.role == LEADER)
        start = frame.poses[int(leaders[0]) if len(leaders) else 0, :2]
        self._time(frame.step)
        self.rec.log("world/route", self.rr.LineStrips2D([start + self.route],
                                                         colors=(230, 180, 0), radii=0.04))

    def flush(self) -> None:
        """Send the buffered frames as columns and flush the file."""
        if self.buf:
            self._send(self.buf)
            self.buf = []
        self.rec.flush(timeout_sec=10.0)
        self.last_flush = time.monotonic()

    def _send(self, frames: list[TickFrame]) -> None:
        rr = self.rr
        steps = np.array([f.step for f in frames], dtype=np.int64)
        T, n = len(frames), self.n
        poses = np.stack([f.poses for f in frames])  # (T, N, 3)
        xy = poses[:, :, :2].reshape(-1, 2)
        each = [n] * T
        role = np.stack([f.role for f in frames])
        self._cols("world/robots", steps, rr.Points2D.columns(
            positions=xy, colors=ROLE_RGB[role.reshape(-1)]).partition(each))
        self._cols("world/trails", steps, rr.Points2D.columns(positions=xy).partition(each))
        heading = HEADING_ARROW_M * np.stack([np.cos(poses[:, :, 2]), np.sin(poses[:, :, 2])],
                                             axis=-1).reshape(-1, 2)
        self._cols("world/headings", steps, rr.Arrows2D.columns(
            origins=xy, vectors=heading).partition(each))
        self._send_follow(frames, steps)
        self._send_inboxes(frames, steps)
        self._send_swarm(frames, steps)
        self._send_robots(frames, steps)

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

    def _send_swarm(self, frames: list[TickFrame], steps: np.ndarray) -> None:
        S = self.rr.Scalars.columns
        self._cols("swarm/mean_error_m", steps, S(scalars=[f.mean_error_m for f in frames]))
        self._cols("swarm/min_separation_m", steps,
                   S(scalars=[f.min_separation_m for f in frames]))
        self._cols("swarm/untracked", steps, S(scalars=[float(f.untracked) for f in frames]))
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
                self._cols(f"robots/{i}/{name}", steps[rows], S(scalars=v))

    def close(self, text: str, summary: dict[str, Any] | None = None) -> None:
        """Last frames, the summary's events, the end line; write the footer."""
        self.flush()
        if summary is not None:
            self.events_from_summary(summary)
        self.event(text)
        self.rec.flush(timeout_sec=10.0)
        self.rec.disconnect()


def end_line(summary: dict[str, Any]) -> str:
    """The `events` line that ends a run, from its summary."""
    err = summary.get("mean_error_m")
    sep = summary.get("min_separation_m")
    tps = (summary.get("timing") or {}).get("steps_per_s")
    word = "interrupted" if summary.get("interrupted") else "end"
    return (f"{word}: {summary.get('steps')} steps, mean error "
            f"{'-' if err is None else f'{err:.4f}'} m, convergence step "
            f"{summary.get('convergence_step')}, min separation "
            f"{'-' if sep is None else f'{sep:.3f}'} m, valid V {summary.get('valid_v')}"
            + ("" if tps is None else f", {tps:.0f} ticks/s"))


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
