"""The PettingZoo environment (launcher/rl.py): the API conformance test, seeded
determinism, and that its observations are the controller API's."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test  # noqa: E402

from launcher.rl import RewardInput, SwarmParallelEnv  # noqa: E402
from model.faultplan import plan_from_options  # noqa: E402
from model.spec import spec_for  # noqa: E402


def test_parallel_api_test_passes() -> None:
    parallel_api_test(SwarmParallelEnv(n=5, max_steps=60), num_cycles=100)


def test_parallel_api_test_passes_with_a_crash() -> None:
    spec = spec_for(5, 40, 0, faults=plan_from_options(None, ["3@10"], None, None, 0, None))
    env = SwarmParallelEnv(spec=spec, max_steps=40, formation=False)
    parallel_api_test(env, num_cycles=100)
    env.reset(seed=1)
    for _ in range(10):
        _, _, term, _, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert term["robot_3"] and "robot_3" not in env.agents and len(env.agents) == 4


def rollout(seed: int, steps: int = 50) -> list[tuple[dict, dict]]:  # type: ignore[type-arg]
    env = SwarmParallelEnv(n=6, max_steps=steps)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)  # the actions: one sequence for both rollouts
    out = [(obs, {})]
    while env.agents:
        acts = {a: rng.uniform(env.action_space(a).low, env.action_space(a).high)
                for a in env.agents}
        obs, rew, _, _, _ = env.step(acts)
        for a, o in obs.items():
            if a in env.agents:
                assert env.observation_space(a).contains(o)
        out.append((obs, rew))
    return out


def test_same_seed_and_actions_give_identical_observations_and_rewards() -> None:
    a, b = rollout(7), rollout(7)
    assert len(a) == len(b) == 51
    for (oa, ra), (ob, rb) in zip(a, b, strict=True):
        assert oa.keys() == ob.keys() and ra == rb
        assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    c = rollout(8)
    assert not np.array_equal(a[0][0]["robot_1"], c[0][0]["robot_1"])  # the seed matters


def test_reset_with_the_seed_replays_the_episode() -> None:
    env = SwarmParallelEnv(n=4, max_steps=20)
    first, _ = env.reset(seed=3)
    env.step({a: np.array([0.3, 0.5], np.float32) for a in env.agents})
    again, _ = env.reset(seed=3)
    assert all(np.array_equal(first[k], again[k]) for k in first)


def test_observations_hold_what_a_robot_senses_and_rewards_are_slot_errors() -> None:
    env = SwarmParallelEnv(n=5, max_steps=10, max_detections=3)
    obs, _ = env.reset(seed=2)
    o = obs["robot_1"]
    assert o.shape == (6 + 4 * 3,) and o.dtype == np.float32
    assert o[1:6].tolist() == [0.0] * 5  # no command yet: odometry at rest, at its origin
    det = o[6:].reshape(3, 4)
    valid = det[det[:, 0] == 1.0]
    assert len(valid) and (np.diff(valid[:, 1]) >= 0).all()  # nearest first
    obs, rew, _, _, _ = env.step({a: np.array([0.5, 0.0], np.float32) for a in env.agents})
    assert obs["robot_1"][1] == pytest.approx(0.5)  # the command applied is in odometry
    assert obs["robot_1"][3] == pytest.approx(0.05)
    assert all(r <= 0 for r in rew.values())
    assert rew["robot_0"] == pytest.approx(np.mean([rew[f"robot_{i}"] for i in range(1, 5)]))


def test_a_reward_function_replaces_the_default() -> None:
    def speed(r: RewardInput) -> dict[str, float]:
        return {a: float(v[0]) for a, v in r.actions.items()}

    env = SwarmParallelEnv(n=3, max_steps=5, reward_fn=speed)
    env.reset(seed=0)
    _, rew, _, _, _ = env.step({a: np.array([0.25, 0.0], np.float32) for a in env.agents})
    assert rew == {a: 0.25 for a in env.possible_agents}
    assert not math.isnan(sum(rew.values()))
