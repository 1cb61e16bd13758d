"""A PettingZoo parallel environment over the in-process engine: one agent per robot.

    pip install -e '.[rl]'
    from launcher.rl import SwarmParallelEnv
    env = SwarmParallelEnv(n=5, max_steps=300)
    obs, infos = env.reset(seed=42)
    obs, rewards, terminations, truncations, infos = env.step(
        {a: env.action_space(a).sample() for a in env.agents})

Each step is one tick of the one tick loop (world/lockstep.py): the faults of the tick (the
spec's plan applies unchanged), the inboxes, then the agents' actions as the robots'
outboxes, scoring, integration. An agent sees only what a robot's controller sees
(agents/api.py, through the same adapter), flattened into a float32 vector:

    [0]      compass heading, rad
    [1:3]    odometry: last applied v (m/s) and w (rad/s)
    [3:6]    odometry: x, y (m) and theta (rad) integrated from its own commands since reset
    [6:]     the K = max_detections nearest robots in range, 4 numbers each:
             valid (1, or 0 for padding), range (m), bearing (rad, own frame), their heading
             relative to mine (rad, from the heading each agent broadcasts; 0 if unheard)

An action is (v m/s, w rad/s) in [0, v_max] x [-w_max, w_max]. Each agent broadcasts its
compass heading ({"heading": h}). Rewards, unless `reward_fn` replaces them:

- formation=True (default): the V of docs/method.md with a fixed assignment: robot 0 leads;
  follower i keeps the slot of wing +1 (i odd) or -1 (i even) behind robot i - 2 (robot 0
  for i = 1, 2), at the paper's spacing and angle; its reward is minus its true tracking
  error (m, eq. 5 on ground truth) after the move; the leader's is minus the followers'
  mean. The agents declare this assignment, so summary-style formation metrics apply.
- formation=False: every agent gets the flock's order parameter |mean unit heading|
  (world/flockmetrics.py), in [0, 1].

`reward_fn(RewardInput) -> {agent: reward}` replaces them. Seeding: `reset(seed=s)` runs the
world of `launcher simulate --seed s` (placement, noise, loss: all from s); `reset()` without
a seed draws the next episode's seed from the generator the last seed started. Same seed and
same actions give identical observations and rewards (tests/test_rl.py). A robot that a fault
stops (crash, pause) is terminated; every agent is truncated after `max_steps` ticks.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # the optional extra
    raise ImportError("launcher.rl needs the [rl] extra: pip install -e '.[rl]' "
                      f"(pettingzoo, gymnasium): {exc}") from None

from agents.api import Action, ControllerRobot, Observation, Setup
from agents.robot import robot_rng
from model.geometry import L_D_M, LEFT, RIGHT
from model.kinematics import V_MAX_MPS, W_MAX_RPS
from model.spec import RunSpec, spec_for
from wire.messages import decode_inbox, decode_outbox, encode, outbox_message
from world.flockmetrics import order_parameter
from world.lockstep import LEADER_ID, TickLoop
from world.metrics import true_error

OBS_HEAD = 6  # heading, v, w, x, y, theta
PER_DETECTION = 4  # valid, range, bearing, relative heading


@dataclass(frozen=True)
class RewardInput:
    """What a reward function may use: the tick just integrated, the ground-truth poses
    after it (N x 3: x m, y m, theta rad), which bodies are in the world, the agents that
    acted and their actions (v, w), and the agents' observations before the move."""

    tick: int
    poses: np.ndarray
    present: np.ndarray
    actions: dict[str, np.ndarray]
    observations: dict[str, Observation]


RewardFn = Callable[[RewardInput], dict[str, float]]


def v_assignment(i: int) -> tuple[int | None, int]:
    """The default V's (target, side) of robot i: the leader has none; follower i keeps
    wing LEFT (i odd) or RIGHT (i even) behind robot i - 2 (robot 0 for i = 1, 2)."""
    if i == LEADER_ID:
        return None, 0
    return (LEADER_ID if i <= 2 else i - 2), (LEFT if i % 2 else RIGHT)


class _External:
    """The controller inside each agent's adapter: its actions come from the learner."""

    formation: ClassVar[bool] = True

    def reset(self, setup: Setup) -> None:
        pass

    def step(self, obs: Observation) -> Action:  # never called: the env calls act()
        raise NotImplementedError


class _Exchange:
    """The tick loop's view of the agents (launcher/engine.py's RobotObjects, minus the
    stepping, which `SwarmParallelEnv.step` does)."""

    def __init__(self, env: SwarmParallelEnv) -> None:
        self.env = env

    def live(self) -> set[int]:
        return set(self.env._robots)

    def on_fault(self, tick: int, ev: dict[str, Any]) -> None:
        if ev["kind"] == "badactor":
            ev["detail"]["applied"] = False

    def exchange(self, tick: int, inboxes: dict[int, bytes]) -> dict[int, Any]:
        raise NotImplementedError  # the env drives TickLoop.begin / finish itself


class SwarmParallelEnv(ParallelEnv):  # type: ignore[misc]
    """One agent per robot of a RunSpec's in-process run (module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"name": "bso_swarm_v0", "render_modes": []}

    def __init__(self, n: int = 5, max_steps: int = 300, *, spec: RunSpec | None = None,
                 max_detections: int = 8, formation: bool = True,
                 reward_fn: RewardFn | None = None) -> None:
        """`spec`: the run (n, route, seed, faults...; its controller is ignored); else
        spec_for(n, max_steps, seed 0). max_steps overrides the spec's steps."""
        base = spec or spec_for(n, max_steps, 0)
        self.spec = replace(base, steps=max_steps, control=replace(
            base.control, controller="launcher.rl:_External",
            behaviour="formation" if formation else "flocking")).check()
        self.formation, self.reward_fn = formation, reward_fn
        self.k_det = max_detections
        self.possible_agents = [f"robot_{i}" for i in range(self.spec.n)]
        self.agents: list[str] = []
        self._seeds = np.random.default_rng(self.spec.seed)
        self._robots: dict[int, ControllerRobot] = {}
        self._obs: dict[int, Observation] = {}
        hi = np.concatenate([[math.pi, V_MAX_MPS, W_MAX_RPS, np.inf, np.inf, math.pi],
                             np.tile([1.0, np.inf, math.pi, math.pi], self.k_det)])
        lo = np.concatenate([[-math.pi, 0.0, -W_MAX_RPS, -np.inf, -np.inf, -math.pi],
                             np.tile([0.0, 0.0, -math.pi, -math.pi], self.k_det)])
        self._obs_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32),
                                     dtype=np.float32)
        self._act_lo = np.array([0.0, -W_MAX_RPS], dtype=np.float32)
        self._act_hi = np.array([V_MAX_MPS, W_MAX_RPS], dtype=np.float32)

    @functools.cache  # noqa: B019 - one space object per agent (the API)
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(self._act_lo, self._act_hi, dtype=np.float32)

    # -- episodes ----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
            episode = seed
        else:
            episode = int(self._seeds.integers(2**31))
        self.run_spec = replace(self.spec, seed=episode).check()
        self.loop = TickLoop(self.run_spec, None, "rl")
        self._ex = _Exchange(self)
        self._robots = {i: ControllerRobot(_External, Setup(
            i, self.spec.n, robot_rng(episode, i))) for i in self.loop.world.ids}
        self.tick = 0
        obs = self._begin()
        self.agents = [a for a in self.possible_agents if a in obs]
        return obs, {a: {"tick": 0, "seed": episode} for a in self.agents}

    def _begin(self) -> dict[str, np.ndarray]:
        """Tick self.tick's faults and inboxes; the observations of the robots served."""
        self._alive, inboxes = self.loop.begin(self.tick, self._ex)
        self._obs = {i: self._robots[i].observe(decode_inbox(
            data, expect_to=i, check_content=False, user=True)) for i, data in inboxes.items()}
        return {f"robot_{i}": self._vector(o) for i, o in self._obs.items()}

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, float],
                                                    dict[str, bool], dict[str, bool],
                                                    dict[str, dict[str, Any]]]:
        k = self.tick
        acts: dict[str, np.ndarray] = {}
        outs = {}
        for i, ob in self._obs.items():
            a = np.asarray(actions.get(f"robot_{i}", (0.0, 0.0)), dtype=np.float64).reshape(2)
            acts[f"robot_{i}"] = a
            target, side = v_assignment(i) if self.formation else (None, 0)
            act = Action(float(a[0]) if math.isfinite(a[0]) else 0.0,
                         float(a[1]) if math.isfinite(a[1]) else 0.0,
                         {"heading": ob.heading_rad}, leader=self.formation and i == LEADER_ID,
                         side=side, target=target)
            out = self._robots[i].act(ob, act)
            outs[i] = decode_outbox(encode(outbox_message(out)), expect_id=i, user=True)
        self.loop.finish(k, self._alive, outs)
        rewards = self._rewards(RewardInput(k, self.loop.world.poses.copy(),
                                            self.loop.world.present.copy(), acts,
                                            {f"robot_{i}": o for i, o in self._obs.items()}))
        self.tick = k + 1
        before = list(self.agents)
        done = self.tick >= self.spec.steps
        obs = {} if done else self._begin()
        gone = {a for a in before if a not in obs}
        terminations = {a: (a in gone and not done) for a in before}
        truncations = {a: done for a in before}
        obs = {a: obs.get(a, np.zeros(self._obs_space.shape, np.float32)) for a in before}
        infos = {a: {"tick": self.tick} for a in before}
        self.agents = [] if done else [a for a in before if a not in gone]
        return obs, {a: float(rewards.get(a, 0.0)) for a in before}, terminations, \
            truncations, infos

    # -- observations and rewards --------------------------------------------------------------
    def _vector(self, o: Observation) -> np.ndarray:
        od = o.odometry
        v = np.zeros(OBS_HEAD + PER_DETECTION * self.k_det, dtype=np.float64)
        v[:OBS_HEAD] = (o.heading_rad, od.v_mps, od.w_rps, od.x_m, od.y_m, od.theta_rad)
        near = sorted(o.detections, key=lambda d: (d.range_m, d.id))[:self.k_det]
        for n, d in enumerate(near):
            h = o.heard.get(d.id, {}).get("heading")
            rel = math.remainder(h - o.heading_rad, 2 * math.pi) if isinstance(h, float) else 0.0
            b = OBS_HEAD + PER_DETECTION * n
            v[b:b + PER_DETECTION] = (1.0, d.range_m, d.bearing_rad, rel)
        return np.clip(v, self._obs_space.low, self._obs_space.high).astype(np.float32)

    def _rewards(self, r: RewardInput) -> dict[str, float]:
        if self.reward_fn is not None:
            return self.reward_fn(r)
        if not self.formation:
            order = order_parameter(r.poses[r.present][:, 2])
            return dict.fromkeys(r.actions, 0.0 if math.isnan(order) else order)
        out: dict[str, float] = {}
        errs = []
        for a in r.actions:
            i = int(a.removeprefix("robot_"))
            target, side = v_assignment(i)
            if target is None:
                continue
            e = true_error(r.poses, i, target, side, L_D_M)
            out[a] = -math.hypot(e[0], e[1])
            errs.append(out[a])
        lead = f"robot_{LEADER_ID}"
        if lead in r.actions:
            out[lead] = float(np.mean(errs)) if errs else 0.0
        return out
