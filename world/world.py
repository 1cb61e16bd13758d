"""The world: ground-truth poses, what each robot may receive, and one integration step.

`World.inbox_bytes()` builds tick k's inbox for every live robot from the poses at k and the
broadcasts received at k-1 (a broadcast reaches robots one tick after it was sent, as on a
real radio); `World.apply(outboxes)` stores the broadcasts and integrates eq. (1) once.
Faults (world.faults.FaultRunner) change the world only through five methods: `set_present`,
`set_sensor_noise`, `install_links`, `install_body_faults` and `place`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from model import kinematics
from model.kinematics import DT_S, Limits
from wire.messages import bc_entry, encode, encode_inbox, encode_inbox_entries
from world import placement, sensing
from world.sensing import SensorConfig

if TYPE_CHECKING:
    from world.faults import BodyFaults, LinkModel

WORLD_SEED_KEY = 0  # spawn_key of the world's own stream (sensor noise)
PLACEMENT_SEED_KEY = 2  # spawn_key of the initial placement


@dataclass(frozen=True)
class WorldConfig:
    n_robots: int
    dt_s: float = DT_S
    limits: Limits = field(default_factory=Limits)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    area_m: float | None = None  # None: placement.area_for(n_robots)

    def __post_init__(self) -> None:
        if self.n_robots < 1:
            raise ValueError(f"need at least 1 robot, got {self.n_robots}")
        if not self.dt_s > 0:
            raise ValueError(f"dt must be positive, got {self.dt_s}")


class World:
    """Ground truth for robots 0..N-1 (robot 0 starts as the leader)."""

    def __init__(self, cfg: WorldConfig, seed: int, absent: tuple[int, ...] = ()) -> None:
        """`absent`: robots not in the world at the start (world.faults.Arrive adds them)."""
        self.cfg = cfg
        self.ids = list(range(cfg.n_robots))
        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(WORLD_SEED_KEY,)))
        place_rng = np.random.default_rng(
            np.random.SeedSequence(seed, spawn_key=(PLACEMENT_SEED_KEY,)))
        self.poses = placement.place(cfg.n_robots, place_rng, cfg.area_m, cfg.sensor.range_m,
                                     absent=absent)
        self.present = np.ones(cfg.n_robots, dtype=bool)  # bodies in the world
        self.present[list(absent)] = False
        self.broadcasts: dict[int, dict[str, Any]] = {}
        self.tick = 0
        self.links: LinkModel | None = None  # drops, delays, partitions (install_links)
        self.body: BodyFaults | None = None  # sensor bias, dropouts, wheel slip
        self.sent: dict[int, dict[int, dict[str, Any]]] = {}  # with links: tick -> broadcasts
        # for the recording: per robot, the ids whose broadcast its last inbox carried (what
        # it heard, after drops and partitions); [] for a robot not served
        self.inbox_ids: list[list[int]] = [[] for _ in self.ids]

    @property
    def t_s(self) -> float:
        return self.tick * self.cfg.dt_s

    # -- what faults may change (world.faults.FaultWorld) --------------------------------------
    def set_present(self, i: int, present: bool) -> None:
        """Put robot i's body in the world or take it out (a removed crash, a late robot)."""
        self.present[i] = present

    def set_sensor_noise(self, range_m: float, bearing_rad: float) -> None:
        """Gaussian sigmas of every detection's range (m) and bearing (rad) from now on."""
        sensor = dataclasses.replace(self.cfg.sensor, range_noise_m=range_m,
                                     bearing_noise_rad=bearing_rad)
        self.cfg = dataclasses.replace(self.cfg, sensor=sensor)

    def install_links(self, links: LinkModel) -> None:
        """Route every broadcast through `links` (drops, delays, partitions) from now on."""
        self.links = links

    def install_body_faults(self, body: BodyFaults) -> None:
        """Pass every detection and applied command through `body` (bias, dropout, slip)."""
        self.body = body

    def place(self, i: int, x: float, y: float, theta: float) -> None:
        """Set robot i's body down at (x, y) m, heading theta rad (an arriving robot)."""
        self.poses[i] = (x, y, theta)
        self.present[i] = True

    # -- a tick ------------------------------------------------------------------------------
    def detections(self) -> list[list[sensing.Detection]]:
        return sensing.detections(self.poses, self.ids, self.cfg.sensor, self.rng, self.present)

    def inbox_bytes(self, to: list[int] | None = None) -> dict[int, bytes]:
        """Tick k's encoded inbox for each id in `to` (default: every robot): its detections
        and the broadcasts of exactly the robots within its sensor's reach, each broadcast
        encoded once. Under a bias or dropout (BodyFaults) the detections are the sensor's
        reading; a neighbour whose detection dropped out is still heard."""
        dets = self.detections()
        to = self.ids if to is None else to
        seen = dets if self.body is None else self.body.sense(self.tick, dets, to)
        self.inbox_ids = [[] for _ in self.ids]
        if self.links is not None:
            return self._inbox_bytes_links(self.links, dets, seen, to)
        entries = {j: bc_entry(j, encode(bc)) for j, bc in self.broadcasts.items()}
        heading = self.poses[:, 2].tolist()
        tick, t = self.tick, self.t_s
        out = {}
        for i in to:
            det = seen[i]  # (j, range, bearing) tuples: encoded as [j, range, bearing]
            ids = [d[0] for d in dets[i] if d[0] in entries]
            self.inbox_ids[i] = ids
            out[i] = encode_inbox_entries(i, tick, tick, t, heading[i], det,
                                          [entries[j] for j in ids])
        return out

    def _inbox_bytes_links(self, links: LinkModel, dets: list[list[sensing.Detection]],
                           seen: list[list[sensing.Detection]], to: list[int],
                           ) -> dict[int, bytes]:
        """inbox_bytes under faults: j's broadcast reaching i now is the one the LinkModel
        picks (sent 1 + delay ticks ago, not dropped, not cut by a partition)."""
        groups = links.groups_at(self.tick)
        enc: dict[tuple[int, int], bytes] = {}
        out = {}
        for i in to:
            det = [[j, r, b] for j, r, b in seen[i]]
            ids, per = [], {}
            for j, _, _ in dets[i]:
                s = links.pick(self.tick, j, i, self.sent, groups)
                if s is None:
                    continue
                if (s, j) not in enc:
                    enc[(s, j)] = encode(self.sent[s][j])
                ids.append(j)
                per[j] = enc[(s, j)]
            self.inbox_ids[i] = ids
            out[i] = encode_inbox(i, self.tick, self.tick, self.t_s, float(self.poses[i, 2]),
                                  det, ids, per)
        return out

    def apply(self, outboxes: dict[int, dict[str, Any]]) -> None:
        """Store broadcasts and integrate one step; a robot without an outbox stands still
        and its previous broadcast is withdrawn (it said nothing this tick)."""
        cmd = np.zeros((self.cfg.n_robots, 2))
        new_bc: dict[int, dict[str, Any]] = {}
        for i, out in outboxes.items():
            cmd[i] = out["cmd"]
            new_bc[i] = out["bc"]
        self.broadcasts = new_bc
        if self.body is not None:
            cmd = self.body.actuate(self.tick, cmd, list(outboxes), self.cfg.limits)
        if self.links is not None:
            self.sent[self.tick] = new_bc
            for old in [t for t in self.sent if t < self.tick - self.links.max_delay]:
                del self.sent[old]
        self.poses = kinematics.step(self.poses, cmd, self.cfg.dt_s, self.cfg.limits)
        self.tick += 1
