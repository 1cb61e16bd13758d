"""A robot: inbox in, outbox out, all state inside the object.

`Robot.step(inbox) -> outbox` is everything a robot decides. It reads only its inbox: its own
compass heading, its detections (id, range, bearing) and the broadcasts of the robots it
senses; no world coordinates, no other robot's velocity. The in-process engine and the robot
process (agents.node) run this same object. What produces the command each tick (leading,
tracking a slot, circling back to it, heading for the join point, holding) is the robot's
mode, an explicit state machine in agents.modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from agents import avoidance, election, formation
from agents.api import Action, Observation, Setup
from agents.election import LeaderView, Outcome, candidate_rank
from agents.formation import Seen
from agents.modes import CIRCLING, ON_SLOT, Mode, ModeEvent, initial_mode, next_mode
from agents.pid import IncrementalPid
from agents.route import LEADER_SPEED_MPS, RouteFollower, point_at, route_length, straight_route
from agents.tracking import TargetFilter
from agents.tuner import GainBounds, OnlineTuner, TrackState, TunerConfig
from model.geometry import L_D_M, LEFT, NO_SIDE, RIGHT, phi_d_for_side, relative_error
from model.kinematics import DT_S, V_MAX_MPS, W_MAX_RPS, wrap_scalar

# A good fixed gain set, found offline (scripts/compare_tuning.py, docs/comparison.md).
DEFAULT_FIXED_GAINS = (1.772, 0.176, 0.0, 2.824, 0.09, 0.0, 3.335, 0.153, 0.0)
NAIVE_FIXED_GAINS = (0.5, 0.0, 0.0, 0.5, 0.0, 0.0, 0.5, 0.0, 0.0)  # a plain P controller
VEL_FILTER_ALPHA = 0.3  # EMA weight of a new slot-velocity sample
VEL_WARMUP_SAMPLES = 10  # samples before the slot-velocity estimate is trusted
HEADING_GAIN = 2.0
REAPPROACH_AHEAD_M = 0.15  # past the slot by more than this, with the slot slow (it jitters
SLOT_STILL_MPS = 0.15  # when its robot is jostled; cruising is 0.25 m/s): the robot cannot
# back up (v >= 0), so after STILL_TICKS of that it circles back behind the slot
STILL_TICKS = 30  # ... for 3 s in a row (a slot pausing for a jam is not a stopped swarm)
REAPPROACH_BACK_M = 0.8  # the point it circles back to: this far behind the slot
REAPPROACH_DONE_M = 0.15
CLEAR_BACK_RANGE_M = 2.5  # robust: robots this near may keep the point to circle back to
REAPPROACH_NEAR_M = 0.4  # once there, it stays "there" within this (while turning)
REAPPROACH_ALIGNED_RAD = 0.3  # and turns on the spot until this close to the slot heading
ROUTE_END_M = 0.1  # progress this close to the route's length: the route is over
FORMED_IN_M = 0.5  # tracking error below which a robot counts as in formation ...
FORMED_OUT_M = 1.0  # ... and above which it no longer does (hysteresis)
# with the slot-error filter on (noisy sensing): at a still slot, a formed robot does not
# move forward unless the filtered e_x exceeds this many spreads of its noise (v >= 0 clips
# the backward half of every noise kick, so without it robots creep past still slots)
DEADBAND_SIGMAS = 3.0
NOISE_EMA = 0.02  # weight of a new squared innovation in the sensor-noise estimate
AVOID_SIGMAS = 2.0  # and anti-collision's speed cap keeps this many noise spreads more
BC_HOLD_TICKS = 5  # a neighbour's last broadcast stands in for a missing one this long
DET_HOLD_TICKS = 5  # Kalman target filter: a target's lost detection predicted this long
ROBOT_SEED_KEY = 1  # spawn_key prefix of the robots' random streams
LEADER_ID = 0  # robot 0 starts as the leader (world.lockstep.LEADER_ID)
BEHAVIOURS = ("formation", "flocking")
TUNINGS = ("bso", "fixed", "pso", "random")  # pso, random: baselines (agents.pso)
TARGET_FILTERS = ("ema", "kalman")  # --target-filter (docs/robust.md)
CONTROLS = ("paper", "robust")  # the paper's method as published; robust: docs/robust.md
# groups of broadcast fields the paper does not have (it has role, heading, side and the
# relayed leader heading): "prog" the leader's route progress (its change per tick is the
# leader's speed), "offsets" lx, ly (me -> leader, relayed hop by hop), "claims" formed,
# target, tdist (who follows whom, and whether it is in formation)
ABLATIONS = ("prog", "offsets", "claims")
ROBUST_NOISE_WEIGHT = 4.0  # weight of the tuner's noisy rollout (agents.tuner)
# the robust tuner searches this band round each gain of DEFAULT_FIXED_GAINS (a derivative
# gain of 0 there may grow to ROBUST_KD_MAX): unbounded, BSO-OS picked large kd and ki that
# a robot's own rollout rewards but that pass a target's jitter down a wing, amplified
# (docs/robust.md)
ROBUST_GAIN_BAND = (0.8, 1.2)
ROBUST_KD_MAX = 0.05
ROBUST_RANGE_SIGMAS = 3.0  # anti-collision keeps this many range-noise spreads more
STALL_TICKS = 30  # robust: wanting > STALL_WANTED_MPS, moving < STALL_MOVING_MPS this long
STALL_WANTED_MPS = 0.05  # (3 s) is a stall ...
STALL_MOVING_MPS = 0.02
ESCAPE_TICKS = 25  # ... escaped by creeping towards the freest bearing for 2.5 s
ESCAPE_FACING_RAD = 0.3  # (turning on the spot until facing it this closely)
STILL_FILTER = 0.05  # robust: the slot-error filter's weight while the swarm stands still
SETTLE_TOL_M = 0.02  # robust, at a still slot: an offset beyond this (or SETTLE_SIGMAS
SETTLE_SIGMAS = 3.0  # spreads of the measured error) for SETTLE_TICKS is driven out
KALMAN_SETTLE_SIGMAS = 4.5  # with the Kalman target filter: a settle swings the slot of
# every robot behind (the metric judges a slot by its target's heading) and the filtered
# error is small anyway, so only larger offsets are worth it (5 cm + 10 % loss, the
# development seeds 101-110: N = 11 9/10 and N = 21 10/10 converged, against 8/10 and 9/10
# at 3 spreads, which held the V closer where it converged: 0.031 against 0.041 m at N = 21)
SETTLE_TICKS = 20
SETTLE_DONE = 0.5  # ... until within this share of the tolerance
SETTLE_MPS = 0.1  # at this speed at most
SETTLE_MAX_TICKS = 100  # a settle not done in 10 s is given up (and not retried for 10 s)
SETTLE_FACING_RAD = 0.15  # turning on the spot first until the slot is this near ahead
SETTLE_ALIGNED_RAD = 0.03  # and at the end until facing the slot's heading this closely
NOISE_SEED_KEY = 2  # spawn_key tail of a robot's noisy-rollout stream
# robust, the leader once its route is over: a V does not stand on dead bodies
BODY_SILENT_TICKS = 20  # a sensed robot that has said nothing for 2 s is a body
BODY_CLEAR_M = 0.8  # a body this close to a slot of the V blocks it (d_s = 0.5 m, plus margin)
CLEAR_MPS = 0.1  # the leader moves its V on along its last heading at this speed ...
CLEAR_MAX_M = 15.0  # ... for at most this far past the route's end
DETOUR_RANGE_M = 3.0  # robust: walls of bodies within this range are gone round ...
DETOUR_MIN_MPS = 0.02  # ... by a robot that wants to drive at least this fast ...
DETOUR_MPS = 0.2  # ... at up to this speed


def robot_rng(seed: int, robot_id: int) -> np.random.Generator:
    """The robot's own random stream, a function of (seed, id) only."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ROBOT_SEED_KEY, robot_id)))


@dataclass(frozen=True)
class RobotConfig:
    dt_s: float = DT_S
    v_max_mps: float = V_MAX_MPS
    w_max_rps: float = W_MAX_RPS
    l_d_m: float = L_D_M
    behaviour: str = "formation"
    tuning: str = "bso"
    fixed_gains: tuple[float, ...] = DEFAULT_FIXED_GAINS
    tuner: TunerConfig = field(default_factory=TunerConfig)
    route: tuple[tuple[float, float], ...] = field(default_factory=straight_route)
    leader_speed_mps: float = LEADER_SPEED_MPS
    # weight of a new measurement of the slot error (x, y) against its prediction from the
    # last estimate, my own move and the slot velocity estimated; 1 = no filter (the paper)
    error_filter: float = 1.0
    control: str = "paper"  # CONTROLS
    # broadcast fields beyond the paper's that receivers do not use (ABLATIONS; the
    # ablation of the paper's information, docs/method.md)
    ignore: frozenset[str] = frozenset()
    # how a follower smooths its target's detections under noise: "ema", the slot-error
    # filter of weight error_filter; "kalman", agents.tracking (docs/robust.md)
    target_filter: str = "ema"

    def __post_init__(self) -> None:
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"unknown behaviour {self.behaviour!r}; choose {BEHAVIOURS}")
        if self.tuning not in TUNINGS:
            raise ValueError(f"unknown tuning {self.tuning!r}; choose {TUNINGS}")
        if len(self.fixed_gains) != 9:
            raise ValueError("fixed_gains needs 9 values")
        if not 0 < self.leader_speed_mps <= self.v_max_mps:
            raise ValueError("leader speed must be in (0, v_max]")
        if not 0 < self.error_filter <= 1:
            raise ValueError(f"error filter must be in (0, 1], got {self.error_filter}")
        if not self.ignore <= set(ABLATIONS):
            raise ValueError(f"unknown ablation {sorted(self.ignore - set(ABLATIONS))}")
        if self.control not in CONTROLS:
            raise ValueError(f"unknown control {self.control!r}; choose {CONTROLS}")
        if self.target_filter not in TARGET_FILTERS:
            raise ValueError(f"unknown target filter {self.target_filter!r}; choose "
                             f"{TARGET_FILTERS}")

    @property
    def kalman(self) -> bool:
        return self.target_filter == "kalman"

    @property
    def filtering(self) -> bool:
        """Noisy sensing is smoothed (either filter): the noise-aware pieces are on."""
        return self.error_filter < 1.0 or self.kalman

    @property
    def robust(self) -> bool:
        return self.control == "robust"


def make_config(route: str = "straight", behaviour: str = "formation",
                tuning: str = "bso", error_filter: float = 1.0,
                control: str = "paper", ignore: tuple[str, ...] = (),
                target_filter: str = "ema") -> RobotConfig:
    """The robot configuration of a run, from the options every engine shares."""
    from agents.route import named_route

    tuner = TunerConfig()
    if control == "robust":  # online tuning in a band round the validated fixed set
        lo = tuple(ROBUST_GAIN_BAND[0] * g for g in DEFAULT_FIXED_GAINS)
        hi = tuple(ROBUST_GAIN_BAND[1] * g if g > 0 else ROBUST_KD_MAX
                   for g in DEFAULT_FIXED_GAINS)
        tuner = TunerConfig(noise_weight=ROBUST_NOISE_WEIGHT, bounds=GainBounds(lo, hi))
    return RobotConfig(route=named_route(route), behaviour=behaviour, tuning=tuning,
                       error_filter=error_filter, control=control, tuner=tuner,
                       ignore=frozenset(ignore), target_filter=target_filter)


class SlotVelocityEstimator:
    """Slot velocity in the follower frame from two successive relative positions and the
    robot's own motion in between (odometry), plus the slot's turn rate; EMA-filtered."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.prev: tuple[float, float, float] | None = None  # slot (x, y, heading abs)
        self.samples = 0
        self.vel = (0.0, 0.0)
        self.turn = 0.0

    def update(self, e: tuple[float, float, float], slot_heading: float, v: float,
               dtheta: float, dt_s: float) -> None:
        """e: current slot error (x, y in the current frame); v, dtheta: own last move."""
        if self.prev is not None:
            c, s = math.cos(dtheta), math.sin(dtheta)
            px = v * dt_s + c * e[0] - s * e[1]  # current slot in the previous frame
            py = s * e[0] + c * e[1]
            vx, vy = (px - self.prev[0]) / dt_s, (py - self.prev[1]) / dt_s
            vx, vy = c * vx + s * vy, -s * vx + c * vy  # into the current frame
            a = VEL_FILTER_ALPHA
            self.vel = (a * vx + (1 - a) * self.vel[0], a * vy + (1 - a) * self.vel[1])
            turn = wrap_scalar(slot_heading - self.prev[2]) / dt_s
            self.turn = a * turn + (1 - a) * self.turn
            self.samples += 1
        self.prev = (e[0], e[1], slot_heading)

    def still(self) -> bool:
        """The estimate is trusted (VEL_WARMUP_SAMPLES) and slower than SLOT_STILL_MPS."""
        return self.samples >= VEL_WARMUP_SAMPLES and math.hypot(*self.vel) < SLOT_STILL_MPS


class Robot:
    """One robot's whole decision state. `step` maps an inbox dict to an outbox dict."""

    def __init__(self, robot_id: int, cfg: RobotConfig, seed: int, leader: bool,
                 rng: np.random.Generator | None = None) -> None:
        """`rng`: the robot's stream (default robot_rng(seed, robot_id), as the API's
        Setup.rng is)."""
        self.id = robot_id
        self.cfg = cfg
        self.mode = initial_mode(leader)  # what produces my command (agents.modes)
        self.rng = robot_rng(seed, robot_id) if rng is None else rng
        self.seq = 0
        self.side = NO_SIDE
        self.leader_heading: float | None = None
        self.hops = -1
        self.lseq = -1  # freshest leader stamp heard (the leader's own seq), -1 none
        self.relay: Seen | None = None  # the neighbour my leader heading comes from
        self.leader_offset: tuple[float, float] | None = None  # me -> leader, compass frame
        self.last_known_lh: float | None = None
        self.progress_m = 0.0
        self.target: int | None = None
        self.target_dist = math.inf
        self.pid = IncrementalPid(cfg.v_max_mps, cfg.w_max_rps)
        noise_rng = None
        if cfg.robust:
            noise_rng = np.random.default_rng(np.random.SeedSequence(
                seed, spawn_key=(ROBOT_SEED_KEY, robot_id, NOISE_SEED_KEY)))
        self.tuner = (OnlineTuner(cfg.tuner, self.rng, cfg.dt_s, cfg.v_max_mps, cfg.w_max_rps,
                                  cfg.tuning, noise_rng) if cfg.tuning != "fixed" else None)
        self.ranges: dict[int, tuple[int, float, float]] = {}  # robust: id -> (tick, r1, r2)
        self.range_var = 0.0  # robust: estimated variance of a sensed range (m^2)
        self.bearing_var = 0.0  # kalman: estimated variance of a sensed bearing (rad^2)
        self.bearings: dict[int, tuple[int, float, float]] = {}  # kalman: absolute bearings
        self.tf = TargetFilter(cfg.dt_s)  # kalman: my target's position and speed
        self.tf_tick = -1  # last tick the target filter was updated
        self.det_held = 0  # ticks in a row my target's detection was predicted (dropouts)
        self.odo = (0.0, 0.0)  # kalman: my own moves integrated (compass axes)
        self.last_pos: dict[int, tuple[int, float, float]] = {}  # kalman: id -> (tick, x, y)
        self.tick = -1
        self.settling = False  # robust: driving out an offset at a still slot (_settle)
        self.stall_ticks = 0  # robust: ticks held by anti-collision while wanting to move
        self.escape_ticks = 0  # robust: ticks left of an escape (_unstick)
        self.escape_heading = 0.0
        self.goal_bearing: float | None = None  # where this tick's command heads (own frame)
        self.goal_dist: float | None = None  # and how far away that is (m), where known
        self.bodies: list[Seen] = []  # robust: sensed robots silent for BODY_SILENT_TICKS
        self.near: list[Seen] = []  # robust: sensed robots within CLEAR_BACK_RANGE_M
        self.detour_side = 0  # robust: the side of a wall of bodies I go round (0: none)
        self.settle_ticks = 0
        self.cleared_m = 0.0  # robust leader: how far it moved its V off bodies (_clear_v)
        self.quiet_since: dict[int, int] = {}  # robust: sensed id -> tick silent since

        self.fixed = np.asarray(cfg.fixed_gains, dtype=float)
        self.vel_est = SlotVelocityEstimator()
        self.gains: np.ndarray | None = None
        self.route = RouteFollower(cfg.route, cfg.leader_speed_mps)
        self.route_len_m = route_length(cfg.route)
        self.dr_progress_m = 0.0  # the leader's progress as predicted while cut off
        self.last_heading: float | None = None
        self.last_error: tuple[float, float, float] | None = None
        self.formed = False  # in formation (hysteresis on the error); not a mode: kept while
        # circling back, and broadcast
        self.formed_tick = -(10**9)  # last tick I was in formation
        self.still_ticks = 0
        self.noise_var = 0.0  # estimated variance of a slot-error measurement (m^2, per axis)
        self.lid = -1  # id of the leader whose heading I relay (-1 none)
        self.view = LeaderView(robot_id, leader)  # claims heard, elections (agents.election)
        self.events: list[str] = []  # what happened to my role this tick (telemetry)
        self.bc_heard: dict[int, tuple[int, dict[str, Any]]] = {}  # id -> (tick, last bc)
        self.chain = 0  # formed robots of my wing from me outwards (0: not formed)
        self.wings = (-1, -1)  # (left, right) wing lengths, counted by the leader, relayed

    @property
    def leader(self) -> bool:
        """I lead (mode LEADING): the route gives my command, I broadcast role "leader"."""
        return self.mode is Mode.LEADING

    def _event(self, event: ModeEvent) -> None:
        """Feed the mode machine; an illegal event raises (agents.modes.IllegalTransitionError)."""
        self.mode = next_mode(self.mode, event)

    # -- the step ---------------------------------------------------------------------------
    def step(self, inbox: dict[str, Any]) -> dict[str, Any]:
        """Decide this tick's command and broadcast from this tick's inbox."""
        heading = float(inbox["heading"])
        seen = self._seen_held(inbox)
        tick = int(inbox["tick"])
        self.tick = tick
        self.events = []
        self.goal_bearing = None  # where this tick's command heads (own frame)
        self.goal_dist = None
        if self.cfg.robust:
            self.bodies = self._find_bodies(seen, tick)
            self.near = [s for s in seen if s.range_m < CLEAR_BACK_RANGE_M]
        if self.cfg.behaviour == "formation":
            if self.formed:
                self.formed_tick = tick
            if self.leader_heading is not None:  # frozen once the leader is lost; "formed"
                # as of before the loss (a lost leader unforms its wings within ticks)
                recent = tick - self.formed_tick <= election.TIMEOUT_TICKS + 2
                self.view.rank = candidate_rank(recent, self._behind_leader_m())
            view = self.view.update(tick, seen)
            if view.became_leader:
                self._take_lead()
            elif view.stepped_down:
                self._step_down()
        else:
            view = Outcome(None, formation.relay_source(seen), lead=self.leader)
        if self.leader:
            v, w = self._lead(heading)
            if self.cfg.robust and self.route.done:
                v, w = self._clear_v(v, w, seen, heading)
        else:
            self._update_roles(view, seen, heading)
            v, w = self._follow(seen, heading)
        if self.cfg.behaviour == "formation":
            self._count_wings(seen)
        near = [(s.range_m, s.bearing_rad) for s in seen]
        if self.cfg.kalman:
            near += self._held_neighbours(seen, heading)
        # noisy sensing (filter on): the speed cap keeps AVOID_SIGMAS noise spreads more
        extra = AVOID_SIGMAS * math.sqrt(self.noise_var) if self.cfg.filtering else 0.0
        if self.cfg.robust or self.cfg.kalman:
            self._track_ranges(seen, tick, heading)
        if self.cfg.robust:
            extra = max(extra, ROBUST_RANGE_SIGMAS * math.sqrt(self.range_var))
        if self.cfg.robust:
            v, w = self._detour(v, w)
        wanted = v
        v, w = avoidance.apply(v, w, near, self.cfg.dt_s, self.cfg.w_max_rps, self.goal_bearing,
                               extra)
        if self.cfg.robust:
            v, w = self._unstick(wanted, v, w, near, heading, extra)
        self.pid.applied(v, w)
        if self.leader:
            self.route.integrate(v, heading, self.cfg.dt_s)
            self.progress_m = self.route.progress_m
        self.last_heading = heading
        self.seq += 1
        return self._outbox(inbox["tick"], v, w, heading)

    def _unstick(self, wanted: float, v: float, w: float, near: list[tuple[float, float]],
                 heading: float, extra: float) -> tuple[float, float]:
        """Robust mode: a robot that wants to move but that anti-collision has held for
        STALL_TICKS (wedged between bodies, dead or alive, turning back and forth) turns to
        the freest bearing (avoidance.free_bearing) and creeps that way for ESCAPE_TICKS,
        under the same speed cap, then tries its own way again."""
        if self.escape_ticks > 0:
            self.escape_ticks -= 1
            err = wrap_scalar(self.escape_heading - heading)
            w = max(-self.cfg.w_max_rps, min(self.cfg.w_max_rps, HEADING_GAIN * err))
            v = avoidance.CREEP_MPS if abs(err) < ESCAPE_FACING_RAD else 0.0
            return (min(v, avoidance.speed_cap(near, self.cfg.dt_s, extra_m=extra)), w)
        held = wanted > STALL_WANTED_MPS and v < STALL_MOVING_MPS
        self.stall_ticks = self.stall_ticks + 1 if held else 0
        if self.stall_ticks >= STALL_TICKS:
            self.stall_ticks = 0
            self.escape_ticks = ESCAPE_TICKS
            self.escape_heading = heading + avoidance.free_bearing(near, self.goal_bearing)
            self.events.append("stalled between bodies: escaping")
        return (v, w)

    def _track_ranges(self, seen: list[Seen], tick: int, heading: float) -> None:
        """Robust mode: the spread of sensed ranges, from second differences of each
        neighbour's range on successive ticks (white noise of variance s^2 gives second
        differences of variance 6 s^2; smooth relative motion adds almost nothing in 0.1 s).
        With the Kalman target filter, the same of bearings (compass frame)."""
        if self.cfg.kalman:
            for s in seen:
                a = heading + s.bearing_rad
                prev = self.bearings.get(s.id)
                if prev is not None and prev[0] == tick - 1 and math.isfinite(prev[2]):
                    d2 = wrap_scalar(a - prev[1]) - wrap_scalar(prev[1] - prev[2])
                    self.bearing_var += NOISE_EMA * (d2 * d2 / 6.0 - self.bearing_var)
                a2 = prev[1] if prev is not None and prev[0] == tick - 1 else math.nan
                self.bearings[s.id] = (tick, a, a2)
        for s in seen:
            prev = self.ranges.get(s.id)
            if prev is not None and prev[0] == tick - 1 and math.isfinite(prev[2]):
                d2 = s.range_m - 2.0 * prev[1] + prev[2]
                self.range_var += NOISE_EMA * (d2 * d2 / 6.0 - self.range_var)
            r2 = prev[1] if prev is not None and prev[0] == tick - 1 else math.nan
            self.ranges[s.id] = (tick, s.range_m, r2)

    def _seen_held(self, inbox: dict[str, Any]) -> list[Seen]:
        """Neighbours, with the last broadcast heard from each kept for BC_HOLD_TICKS when
        this tick's is missing (a lost or late message, docs/faults.md): a body sensed
        without news is not at once a stranger (its target, wing, formed flag)."""
        tick = int(inbox["tick"])
        seen = self._seen(inbox)
        cache = self.bc_heard
        out = []
        for s in seen:
            if s.bc is not None:
                cache[s.id] = (tick, s.bc)
            else:
                held = cache.get(s.id)
                if held is not None and tick - held[0] <= BC_HOLD_TICKS:
                    s = s._replace(bc=held[1])
            out.append(s)
        return out

    @staticmethod
    def _seen(inbox: dict[str, Any]) -> list[Seen]:
        bcs = {int(j): bc for j, bc in inbox["bc"]}
        return [Seen(int(j), float(r), float(b), bcs.get(int(j))) for j, r, b in inbox["det"]]

    def _behind_leader_m(self) -> float | None:
        """How far behind the (last known) leader I am along its heading, m."""
        if self.leader_offset is None or self.last_known_lh is None:
            return None
        lh = self.last_known_lh
        return self.leader_offset[0] * math.cos(lh) + self.leader_offset[1] * math.sin(lh)

    def _take_lead(self) -> None:
        """Elected: continue the route from the swarm's progress, from where I am."""
        self._event(ModeEvent.ELECTED)
        self.side, self.target, self.target_dist = NO_SIDE, None, math.inf
        self.formed = False
        self.route.resume_at(self.progress_m)
        self.events.append(f"leader epoch {self.view.epoch}")

    def _step_down(self) -> None:
        """A better live claim reached me: follow it, choosing my side afresh."""
        self._event(ModeEvent.STEPPED_DOWN)
        self.side = NO_SIDE
        self.leader_heading = None
        self.last_error = None
        self.events.append(f"stepped down for epoch {self.view.epoch}")

    def _lead(self, heading: float) -> tuple[float, float]:
        self.leader_heading = heading
        self.hops = 0
        self.lid = self.id
        self.lseq = self.seq
        self.last_known_lh = heading
        self.leader_offset = (0.0, 0.0)
        self.last_error = None
        cmd = self.route.command(heading, self.cfg.w_max_rps)
        self.goal_bearing = self.route.goal_bearing(heading)
        return cmd

    def _clear_v(self, v: float, w: float, seen: list[Seen],
                 heading: float) -> tuple[float, float]:
        """Robust leader, route over: while a body (a sensed robot silent for
        BODY_SILENT_TICKS) lies within BODY_CLEAR_M of a slot of the V, drive on along my
        heading at CLEAR_MPS (for at most CLEAR_MAX_M), so the V is not laid over it. Two
        leaders lost at the route's end left their bodies on the next leader's first slots:
        the follower there could never form, so nobody behind it could join (N = 31,
        U-turn, docs/robust.md)."""
        if self.cleared_m >= CLEAR_MAX_M:
            return (v, w)
        bodies = self.bodies
        slots = 1 + (len(seen) - len(bodies) + 1) // 2  # a wing of the V of those I sense, +1
        hl = self.cfg.l_d_m
        for s in bodies:
            bx, by = formation.offset(s, heading)
            for side in (LEFT, RIGHT):
                wd = formation.wing_direction(heading, side)
                ux, uy = math.cos(wd), math.sin(wd)
                k = min(slots, max(1, round((bx * ux + by * uy) / hl)))  # its nearest slot
                if math.hypot(bx - k * hl * ux, by - k * hl * uy) < BODY_CLEAR_M:
                    if self.cleared_m == 0.0:
                        self.events.append(f"moving the V off the body of robot {s.id}")
                    self.cleared_m += CLEAR_MPS * self.cfg.dt_s
                    return (CLEAR_MPS, 0.0)
        return (v, w)

    def _find_bodies(self, seen: list[Seen], tick: int) -> list[Seen]:
        """Robust: the sensed robots that have broadcast nothing for BODY_SILENT_TICKS (held
        broadcasts count as heard: _seen_held)."""
        quiet = self.quiet_since
        for s in seen:
            if s.bc is None:
                quiet.setdefault(s.id, tick)
            else:
                quiet.pop(s.id, None)
        return [s for s in seen if tick - quiet.get(s.id, tick) >= BODY_SILENT_TICKS]

    def _detour(self, v: float, w: float) -> tuple[float, float]:
        """Robust: heading somewhere with a wall of bodies in the way (avoidance.detour),
        head for its nearer edge instead, at up to DETOUR_MPS, until the straight way is
        free. Once started, the detour keeps the command (and its side) while the wall is in
        the way, even where my own controller would turn on the spot: handing back there,
        the two turned the robot opposite ways on alternate ticks, for the rest of a run."""
        near = [(s.range_m, s.bearing_rad) for s in self.bodies if s.range_m < DETOUR_RANGE_M]
        if (not near or self.goal_bearing is None
                or (self.detour_side == 0 and v < DETOUR_MIN_MPS)):  # not driving anywhere
            self.detour_side = 0
            return (v, w)
        dist = DETOUR_RANGE_M if self.goal_dist is None else self.goal_dist
        way = avoidance.detour(near, self.goal_bearing, dist, self.detour_side)
        if way is None:
            self.detour_side = 0
            return (v, w)
        brg, self.detour_side = way  # not wrapped: an edge past -pi is still to the right
        self.goal_bearing = wrap_scalar(brg)
        w_max = self.cfg.w_max_rps
        speed = min(DETOUR_MPS, self.cfg.v_max_mps * min(1.0, dist))
        return (speed * max(0.0, math.cos(brg)), max(-w_max, min(w_max, HEADING_GAIN * brg)))

    def _update_roles(self, view: Outcome, seen: list[Seen], heading: float) -> None:
        """Cascade steps 2-3: the leader heading, relayed by the neighbour that carries the
        freshest stamp of the claim I follow (agents.election), and my side."""
        src = view.relay
        self.relay = src
        if view.claim is None:  # leader lost, electing, or none heard yet
            self.leader_heading, self.hops, self.lseq, self.lid = None, -1, -1, -1
            self._dead_reckon_leader()
        elif src is None or src.bc is None:  # a live claim nobody relays this tick
            self._dead_reckon_leader()
        elif src.role == "leader":
            self._set_leader_info(float(src.bc["heading"]), 1, int(src.bc["lseq"]), src.id)
            self.wings = (int(src.bc["wll"]), int(src.bc["wlr"]))
            self.leader_offset = formation.offset(src, heading)
            if "prog" not in self.cfg.ignore:
                self.progress_m = self.dr_progress_m = float(src.bc["prog"])
            if self.side == NO_SIDE:
                self.side = formation.side_from_leader(src, heading, self.leader_heading)  # type: ignore[arg-type]
        else:
            self._set_leader_info(float(src.bc["lh"]), int(src.bc["hops"]) + 1,
                                  int(src.bc["lseq"]), int(src.bc["lid"]))
            self.wings = (int(src.bc["wll"]), int(src.bc["wlr"]))
            if "offsets" not in self.cfg.ignore:
                ox, oy = formation.offset(src, heading)
                self.leader_offset = (ox + float(src.bc["lx"]), oy + float(src.bc["ly"]))
            else:  # known only from sight of the leader, dead-reckoned since
                self._dead_reckon_leader()
            if "prog" not in self.cfg.ignore:
                self.progress_m = self.dr_progress_m = float(src.bc["prog"])
        if self.side == NO_SIDE and self.leader_heading is not None:
            ns = formation.nearest_with_side(seen)
            if ns is not None and ns.bc is not None:
                self.side = int(ns.bc["side"])

    def _count_wings(self, seen: list[Seen]) -> None:
        """The wing lengths, counted back along each wing (formation.chain_behind): the
        leader's are its two wings', a formed follower's is 1 + its follower's."""
        if self.leader:
            self.chain = 0
            self.wings = (formation.chain_behind(self.id, LEFT, seen),
                          formation.chain_behind(self.id, RIGHT, seen))
        else:
            self.chain = 1 + formation.chain_behind(self.id, self.side, seen) if self.formed else 0

    def _set_leader_info(self, lh: float, hops: int, lseq: int, lid: int) -> None:
        self.leader_heading = self.last_known_lh = lh
        self.hops, self.lseq, self.lid = hops, lseq, lid

    def _dead_reckon_leader(self) -> None:
        """No relay this tick: keep the last known leader offset, moved by my own last step
        and by the leader's predicted one: on along the route everyone knows, at its speed,
        from the last progress heard, until the route ends. A cut-off robot thus heads for
        where the swarm went, not where it was (robots left behind by a moving swarm kept
        driving to an empty place and, alone there, led themselves)."""
        if self.leader_offset is not None and self.last_heading is not None:
            d = self.pid.v_prev * self.cfg.dt_s
            ox = self.leader_offset[0] - d * math.cos(self.last_heading)
            oy = self.leader_offset[1] - d * math.sin(self.last_heading)
            p0 = self.dr_progress_m
            p1 = min(self.route_len_m, p0 + self.cfg.leader_speed_mps * self.cfg.dt_s)
            if p1 > p0:
                ax, ay, _ = point_at(self.cfg.route, p0)
                bx, by, _ = point_at(self.cfg.route, p1)
                ox, oy = ox + bx - ax, oy + by - ay
            self.dr_progress_m = p1
            self.leader_offset = (ox, oy)

    def _follow(self, seen: list[Seen], heading: float) -> tuple[float, float]:
        if self.cfg.behaviour == "flocking":
            ref = formation.flock_reference(seen, heading)
            e = None if ref is None else (ref[0], ref[1], wrap_scalar(ref[2] - heading))
            return self._track(e, None if ref is None else ref[2], heading, new_target=False)
        lost = self.leader_heading is None  # leader lost (an election runs) or never heard of
        lh = self.last_known_lh if lost else self.leader_heading
        if lh is None:
            self.target, self.target_dist = None, math.inf
            return self._untracked(None, heading, seen)
        held = self._held_target(seen, heading) if self.cfg.kalman else None
        tgt = formation.select_target(self.id, self.side, heading, lh,
                                      seen if held is None else [*seen, held], self.target,
                                      "claims" not in self.cfg.ignore)
        new = (None if tgt is None else tgt.id) != self.target
        self.target = None if tgt is None else tgt.id
        if tgt is None:
            self.target_dist = math.inf
            if lost and seen and (self.view.electing or self.view.rank < election.NO_RANK // 2):
                # nobody to follow, no leader, and I was in formation or an election runs:
                # hold still until a leader is elected
                self._event(ModeEvent.HOLD)
                self.last_error, self.formed = None, False
                return (0.0, 0.0)
            return self._untracked(lh, heading, seen)  # a straggler: head back, dead-reckoned
        self.target_dist = tgt.range_m
        th_t = float(tgt.bc["heading"])  # type: ignore[index]
        r_m, b_rad = tgt.range_m, tgt.bearing_rad
        if self.cfg.kalman:
            r_m, b_rad = (tgt.range_m, tgt.bearing_rad) if tgt is held else \
                self._filter_target(tgt.range_m, tgt.bearing_rad, heading, th_t, new)
            self.det_held = self.det_held + 1 if tgt is held else 0
        if self.cfg.robust and self.route_over() and self.leader_heading is not None:
            # the swarm stands still: every slot is laid out along the leader's heading (the
            # paper: the target's), so a target turning on the spot to settle (below) does
            # not swing the slot of every robot behind it
            th_t = self.leader_heading
        e = relative_error(r_m, b_rad, th_t, heading, self.cfg.l_d_m,
                           phi_d_for_side(self.side))
        cmd = self._track(e, th_t, heading, new_target=new)
        # in formation only through a target that is: "formed" means connected to the leader
        if "claims" not in self.cfg.ignore:
            self.formed = self.formed and bool(tgt.bc["formed"])  # type: ignore[index]
        return cmd

    def _track(self, e: tuple[float, float, float] | None, slot_heading: float | None,
               heading: float, new_target: bool) -> tuple[float, float]:
        """Incremental PID on error e with BSO-tuned (or fixed) gains."""
        if e is None or slot_heading is None:
            return self._untracked(None, heading)
        dtheta = 0.0 if self.last_heading is None else wrap_scalar(heading - self.last_heading)
        e_raw = e
        if new_target or self.mode not in ON_SLOT:
            self._event(ModeEvent.NEW_SLOT)
            self.formed = False
            self.pid.reset_history(e)
            self.vel_est.reset()
            if self.tuner is not None:
                self.tuner.restart()
        elif self.cfg.error_filter < 1.0 and not self.cfg.kalman:
            assert self.last_error is not None  # on a slot since last tick: its error is known
            e = self._filtered(e, self.last_error, dtheta)
        # the velocity estimator sees the raw measurement (fed the filtered one, the two fed
        # back on each other and the formation drifted)
        self.vel_est.update(e_raw, slot_heading, self.pid.v_prev, dtheta, self.cfg.dt_s)
        if self._slot_unreachable(e):
            return self._reapproach(e)
        if self.cfg.robust:
            cmd = self._settle(e)
            if cmd is not None:
                self.last_error = e
                return cmd
        gains = self.fixed
        if self.tuner is not None:
            sd = self._spread_m() if self.cfg.robust else 0.0
            self.tuner.update(TrackState(e, self.pid.e1, self.pid.e2, self.pid.v_prev,
                                         self.pid.w_prev, self.vel_est.vel, self.vel_est.turn,
                                         sd))
            gains = self.tuner.gains
        self.gains = gains
        self.last_error = e
        err = math.hypot(e[0], e[1])
        self.formed = err < FORMED_IN_M or (self.formed and err < FORMED_OUT_M)
        self.goal_bearing = math.atan2(e[1], e[0])
        self.goal_dist = err
        v, w = self.pid.command(gains, e)
        if self.cfg.filtering and self.formed and e[0] < self._deadband_m() \
                and self.route_over() and math.hypot(*self.vel_est.vel) < SLOT_STILL_MPS:
            v = 0.0  # noisy sensing, still slot, not clearly behind it: do not creep past it
        return (v, w)

    def _settle(self, e: tuple[float, float, float]) -> tuple[float, float] | None:
        """Robust mode, at a still slot: remove an offset that tracking cannot (a unicycle
        that cannot reverse has no way to close a lateral or a backward offset by the PID).
        After SETTLE_TICKS off by more than the tolerance, turn on the spot towards the
        slot, drive to it slowly, turn on the spot to the slot's heading; None: not settling
        (the PID's command stands)."""
        if not (self.route_over() and self.vel_est.still() and self.formed):
            self.settle_ticks, self.settling = 0, False
            return None
        # the tolerance is of the raw measurement's spread (the innovations'), not the
        # filtered one: a robot cannot face a slot 1-2 cm off through 2 cm of noise (it
        # spun on the spot, N = 11, 2 cm)
        sigmas = KALMAN_SETTLE_SIGMAS if self.cfg.kalman else SETTLE_SIGMAS
        tol = max(SETTLE_TOL_M, sigmas * math.sqrt(self.noise_var))
        dist = math.hypot(e[0], e[1])
        off = abs(e[1]) > tol or e[0] < -tol
        if not self.settling:
            self.settle_ticks = self.settle_ticks + 1 if off else 0
            if self.settle_ticks < SETTLE_TICKS:
                return None
            self.settling, self.settle_ticks = True, 0
        self.settle_ticks += 1
        if self.settle_ticks > SETTLE_MAX_TICKS:  # not there in time: back to the PID,
            self.settling, self.settle_ticks = False, -SETTLE_MAX_TICKS  # and wait longer
            return None
        w_max = self.cfg.w_max_rps
        if dist > SETTLE_DONE * tol:
            brg = math.atan2(e[1], e[0])
            w = max(-w_max, min(w_max, HEADING_GAIN * brg))
            if abs(brg) > SETTLE_FACING_RAD:
                return (0.0, w)  # face the slot first
            self.goal_bearing, self.goal_dist = brg, dist
            return (min(SETTLE_MPS, dist), w)
        if abs(e[2]) > SETTLE_ALIGNED_RAD:  # there: face the slot's way
            return (0.0, max(-w_max, min(w_max, HEADING_GAIN * e[2])))
        self.settling, self.settle_ticks = False, 0
        self.pid.reset_history(e)
        return (0.0, 0.0)

    def _weight(self) -> float:
        """The slot-error filter's weight of a new measurement: cfg.error_filter; in robust
        mode STILL_FILTER while the swarm stands still (nothing moves that the prediction
        does not model, so a long average costs no lag and cuts the noise ~2.4 x more)."""
        if self.cfg.robust and self.route_over() and self.vel_est.still():
            return min(self.cfg.error_filter, STILL_FILTER)
        return self.cfg.error_filter

    def _spread_m(self) -> float:
        """Spread of the filtered slot error, from the measured innovation spread (an
        exponential filter of weight A keeps sqrt(A / (2 - A))); the Kalman filter's own."""
        if self.cfg.kalman:
            return self.tf.spread_m()
        a = self._weight()
        return math.sqrt(self.noise_var * a / (2.0 - a))

    def _deadband_m(self) -> float:
        """DEADBAND_SIGMAS times the spread of the filtered slot error."""
        return DEADBAND_SIGMAS * self._spread_m()

    def _filtered(self, e: tuple[float, float, float], prev: tuple[float, float, float],
                  dtheta: float) -> tuple[float, float, float]:
        """The slot error with noisy detections smoothed (cfg.error_filter < 1): last tick's
        estimate moved by the slot's estimated velocity and by my own move (v_prev forward,
        then dtheta), blended with this tick's measurement. e_theta (broadcast heading and
        compass) is not filtered."""
        dt = self.cfg.dt_s
        x = prev[0] + self.vel_est.vel[0] * dt - self.pid.v_prev * dt
        y = prev[1] + self.vel_est.vel[1] * dt
        c, s = math.cos(dtheta), math.sin(dtheta)
        px, py = c * x + s * y, -s * x + c * y
        a = self._weight()
        dx, dy = e[0] - px, e[1] - py
        self.noise_var += NOISE_EMA * (0.5 * (dx * dx + dy * dy) - self.noise_var)
        return (px + a * dx, py + a * dy, e[2])

    def _held_neighbours(self, seen: list[Seen], heading: float) -> list[tuple[float, float]]:
        """Kalman mode: anti-collision keeps clear of a neighbour whose detection dropped
        out, where it was last sensed (up to DET_HOLD_TICKS ago; my own moves since taken
        out), as (range, bearing): a robot does not drive into one it missed for a tick."""
        if self.last_heading is not None:
            c, s = math.cos(self.last_heading), math.sin(self.last_heading)
            v = self.pid.v_prev * self.cfg.dt_s
            self.odo = (self.odo[0] + v * c, self.odo[1] + v * s)
        ox, oy = self.odo
        for n in seen:
            a = heading + n.bearing_rad
            self.last_pos[n.id] = (self.tick, ox + n.range_m * math.cos(a),
                                   oy + n.range_m * math.sin(a))
        here = {n.id for n in seen}
        out = []
        for j, (t, x, y) in list(self.last_pos.items()):
            if j in here:
                continue
            if self.tick - t > DET_HOLD_TICKS:
                del self.last_pos[j]
                continue
            dx, dy = x - ox, y - oy
            out.append((math.hypot(dx, dy), wrap_scalar(math.atan2(dy, dx) - heading)))
        return out

    def _held_target(self, seen: list[Seen], heading: float) -> Seen | None:
        """Kalman mode: my target's detection is missing this tick (a dropout; it was
        there last tick, its broadcast still heard or held): where the filter predicts it,
        for at most DET_HOLD_TICKS in a row, so one lost detection does not make me drop
        my target and pick another (detection dropouts churned targets thousands of times
        per run). None: nothing to hold."""
        if (self.target is None or self.tf_tick != self.tick - 1 or not self.tf.ready
                or self.det_held >= DET_HOLD_TICKS or self.last_heading is None
                or any(s.id == self.target for s in seen)):
            return None
        heard = self.bc_heard.get(self.target)
        if heard is None or self.tick - heard[0] > BC_HOLD_TICKS:
            return None
        bc = heard[1]
        self.tf.own_move(self.pid.v_prev, self.last_heading)
        self.tf_tick = self.tick
        r, b = self.tf.predict(heading, float(bc["heading"]))
        return Seen(self.target, r, b, bc)

    def _filter_target(self, range_m: float, bearing_rad: float, heading: float,
                       target_heading: float, new: bool) -> tuple[float, float]:
        """Kalman mode: my target's detection filtered (agents.tracking), as (range, bearing).
        A new target, or a gap in tracking, starts the filter afresh; my own move since last
        tick (the command applied, along my heading then) moves its odometry frame."""
        if new or self.tf_tick != self.tick - 1 or self.last_heading is None:
            self.tf.reset()
        elif self.tf.ready:
            self.tf.own_move(self.pid.v_prev, self.last_heading)
        self.tf_tick = self.tick
        r, b = self.tf.update(range_m, bearing_rad, heading, target_heading,
                              math.sqrt(self.range_var), math.sqrt(self.bearing_var))
        # the raw measurement's spread per axis (settle tolerance, anti-collision margin)
        self.noise_var = 0.5 * (self.range_var + range_m * range_m * self.bearing_var)
        return r, b

    def route_over(self) -> bool:
        """The leader's relayed progress is at the route's end (within its stopping
        tolerance): the swarm stands still."""
        return self.progress_m >= self.route_len_m - ROUTE_END_M

    def _slot_unreachable(self, e: tuple[float, float, float]) -> bool:
        """Past a slot that stands still, or beside it: the PID (v >= 0) could never get
        to it. Feeds SLOT_UNREACHABLE when tracking; True while circling back."""
        slow = self.vel_est.still()
        # past the slot, or off it to one side (a unicycle cannot move sideways; the PID
        # then asks for no speed): either way a still slot is never reached by tracking
        off_slot = e[0] < -REAPPROACH_AHEAD_M or (not self.formed and abs(e[1]) > FORMED_IN_M)
        self.still_ticks = self.still_ticks + 1 if slow and off_slot else 0
        # the route is over, so every slot stands still: a joiner whose new slot lies
        # behind or beside it goes round at once (waiting 4 s to see the slot is still
        # made each join at N = 51 that much slower)
        joiner = not self.formed and off_slot and self.route_over()
        if self.mode is Mode.TRACKING and (self.still_ticks >= STILL_TICKS or joiner):
            self._event(ModeEvent.SLOT_UNREACHABLE)
        return self.mode in CIRCLING

    def _reapproach(self, e: tuple[float, float, float]) -> tuple[float, float]:
        """Go-to-point to REAPPROACH_BACK_M behind the slot; then the PID takes over again."""
        back = self._clear_back(e) if self.cfg.robust and self.near else REAPPROACH_BACK_M
        px = e[0] - back * math.cos(e[2])
        py = e[1] - back * math.sin(e[2])
        dist = math.hypot(px, py)
        self.last_error = e
        if e[0] > REAPPROACH_AHEAD_M and abs(e[2]) < REAPPROACH_ALIGNED_RAD:
            # the slot is ahead and I face its way (it moved off, or I got behind it): the
            # PID can track it forward again
            self._event(ModeEvent.SLOT_AHEAD)
            self.pid.reset_history(e)
            self._pid_goal(e)
            return self.pid.command(self.gains if self.gains is not None else self.fixed, e)
        if dist < REAPPROACH_DONE_M or (self.mode is Mode.ALIGNING and dist < REAPPROACH_NEAR_M):
            # behind the slot: turn on the spot to the slot's heading, then hand back to the
            # PID (arriving the wrong way round, it would be past the slot again at once)
            self._event(ModeEvent.ARRIVED)
            if abs(e[2]) > REAPPROACH_ALIGNED_RAD:
                return (0.0, math.copysign(min(self.cfg.w_max_rps, HEADING_GAIN * abs(e[2])),
                                           e[2]))
            self._event(ModeEvent.ALIGNED)
            self.pid.reset_history(e)
            self._pid_goal(e)
            return self.pid.command(self.gains if self.gains is not None else self.fixed, e)
        err = math.atan2(py, px)
        self.goal_bearing, self.goal_dist = err, dist
        w = max(-self.cfg.w_max_rps, min(self.cfg.w_max_rps, HEADING_GAIN * err))
        v = self.cfg.v_max_mps * min(1.0, dist) * max(0.0, math.cos(err))
        return (v, w)

    def _clear_back(self, e: tuple[float, float, float]) -> float:
        """Robust, robots near: how far behind the slot to circle back to, the farthest of
        REAPPROACH_BACK_M and shorter ones whose point no robot keeps out (a point inside a
        body's keep-out is never reached: the robot circled round it for the rest of a run;
        a live one may never leave it: my own follower, on its slot behind me, or robots
        waiting at my wing's join point, held a robot there for the rest of a run, N = 51,
        seed 4). My target is not in the way (the slot is behind it)."""
        pts = [(s.range_m * math.cos(s.bearing_rad), s.range_m * math.sin(s.bearing_rad))
               for s in self.near if s.id != self.target]
        c, sn = math.cos(e[2]), math.sin(e[2])
        for back in (REAPPROACH_BACK_M, 0.65, 0.5, 0.35, 0.2):
            px, py = e[0] - back * c, e[1] - back * sn
            if all(math.hypot(px - bx, py - by) >= avoidance.DETOUR_CLEAR_M for bx, by in pts):
                return back
        return 0.2

    def _pid_goal(self, e: tuple[float, float, float]) -> None:
        """Robust, bodies near: the PID heads for the slot again; say so, for the detour and
        anti-collision's choice of tangent. Without it a robot pressed against a body, its
        slot ahead-left, was turned right by the tangent (no goal: the body's side decides)
        and left by its circling back on alternate ticks, for the rest of the run (N = 31,
        three leader losses). Only with bodies near, so that runs without any stay as they
        were measured (robust.md)."""
        if self.cfg.robust and self.bodies:
            self.goal_bearing, self.goal_dist = math.atan2(e[1], e[0]), math.hypot(e[0], e[1])

    def _untracked(self, leader_heading: float | None, heading: float,
                   seen: list[Seen] | None = None) -> tuple[float, float]:
        """Nobody to follow (docs/method.md): head at full speed for the join point of my
        wing (just beyond and outside its farthest formed robot I sense), from the relayed
        or, when cut off, dead-reckoned offset to the leader. No wing or never heard of a
        leader: wait where I am."""
        self._event(ModeEvent.NO_SLOT)
        self.last_error = None
        self.formed = False
        if leader_heading is None or self.side == NO_SIDE or self.leader_offset is None:
            return (0.0, 0.0)
        seen = seen or []
        wl = self.wings[0 if self.side == LEFT else 1]
        px, py = formation.join_point(self.leader_offset, leader_heading, self.side, heading,
                                      seen, max(0.0, (wl - 1) * self.cfg.l_d_m))
        rx, ry = formation.waiting_repulsion(seen, heading)
        px, py = px + rx, py + ry
        err = wrap_scalar(math.atan2(py, px) - heading)
        self.goal_bearing, self.goal_dist = err, math.hypot(px, py)
        w = max(-self.cfg.w_max_rps, min(self.cfg.w_max_rps, HEADING_GAIN * err))
        speed = self.cfg.v_max_mps * min(1.0, math.hypot(px, py))
        return (speed * max(0.0, math.cos(err)), w)

    # -- the outbox -------------------------------------------------------------------------
    def _outbox(self, tick: int, v: float, w: float, heading: float) -> dict[str, Any]:
        tracking = self.last_error is not None
        gains = self.gains
        # with the offsets ablated, unknown until I see the leader: sent as 0 (the wire
        # pairs them with lh), and nobody reads them
        off = self.leader_offset if self.leader_offset is not None else (0.0, 0.0)
        tel: dict[str, Any] = {
            "e": None if self.last_error is None else list(self.last_error),
            "gains": [float(g) for g in gains] if (tracking and gains is not None) else None,
            "fbest": self.tuner.best_f if (tracking and self.tuner and self.tuner.started)
            else None,
            "fmean": self.tuner.mean_f if (tracking and self.tuner and self.tuner.started)
            else None,
        }
        bc = {
            "role": "leader" if self.leader else "follower",
            "heading": heading,
            "side": self.side,
            "lh": self.leader_heading,
            "lseq": self.lseq if self.leader_heading is not None else -1,
            "hops": self.hops,
            "target": -1 if self.target is None else self.target,
            "tdist": self.target_dist if math.isfinite(self.target_dist) else -1.0,
            "prog": self.progress_m,
            "formed": self.leader or self.formed,
            "lx": None if self.leader_heading is None else off[0],
            "ly": None if self.leader_heading is None else off[1],
            "lid": -1 if self.leader_heading is None else self.lid,
            **self.view.broadcast_fields(),
            "chain": self.chain,
            "wll": self.wings[0],
            "wlr": self.wings[1],
        }
        return {"id": self.id, "seq": self.seq, "tick": tick, "cmd": [v, w], "bc": bc,
                "tel": tel}


class PaperController:
    """The paper's robot (Robot above) as a Controller of the API (agents/api.py): what the
    default run uses. Its params are {"config": RobotConfig} (the run spec's control
    section, agents.config.robot_config); robot 0 leads unless restarted. Its broadcast and
    telemetry are the paper's wire forms (wire.schema.BROADCAST, TELEMETRY)."""

    formation: ClassVar[bool] = True

    def reset(self, setup: Setup) -> None:
        cfg = setup.params.get("config", RobotConfig())
        self.robot = Robot(setup.robot_id, cfg, 0, leader=(setup.robot_id == LEADER_ID
                                                          and not setup.restarted),
                           rng=setup.rng)

    def step(self, obs: Observation) -> Action:
        out = self.robot.step({  # Robot reads det as (j, r, b) and bc as (j, bc) pairs
            "tick": obs.tick, "heading": obs.heading_rad, "det": obs.detections,
            "bc": obs.heard.items()})
        v, w = out["cmd"]
        return Action(v, w, out["bc"], out["tel"])
