"""Scripted manipulation experts: they reach robosuite's own success, reproducibly from their seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("robosuite")

from adpo_bench.datasets import manipulation_experts as experts  # noqa: E402
from adpo_bench.tasks import robosuite_sim  # noqa: E402


def fresh_episode(task: str, env_seed: int):
    env = robosuite_sim.make_raw_env(task, seed=env_seed)
    robosuite_sim.seed_env(env, env_seed)
    env.reset()
    return env


def test_lift_expert_lifts_the_cube_and_holds_it() -> None:
    summary = experts.expert_success("lift", episodes=1, seed=3, progress=False)
    episode = summary["per_episode"][0]
    assert summary["success_rate"] == 1.0 and episode["success"]
    assert episode["first_success"] < 150  # well inside the 300-step limit
    assert episode["steps"] == robosuite_sim.LAYOUTS["lift"].horizon
    assert episode["success_at_end"]  # it keeps holding the cube up
    assert summary["mean_length"] == episode["first_success"]


@pytest.mark.parametrize("task", ["can", "square"])
def test_expert_reaches_robosuites_success(task: str) -> None:
    env = fresh_episode(task, env_seed=11)
    assert not env._check_success()
    result = experts.rollout_episode(env, experts.make_expert(task, np.random.default_rng(1)), stop_at_success=True)
    assert result.first_success is not None, result
    assert result.first_success < 0.8 * robosuite_sim.LAYOUTS[task].horizon
    assert env._check_success()


def actions_of(env, task: str, expert_seed: int, steps: int) -> np.ndarray:
    expert = experts.make_expert(task, np.random.default_rng(expert_seed))
    expert.reset(env)
    actions = []
    for _ in range(steps):
        action = expert.act(env)
        actions.append(action)
        env.step(action)
    return np.array(actions)


@pytest.mark.parametrize("task", ["lift", "can", "square"])
def test_same_seed_same_actions(task: str) -> None:
    first = actions_of(fresh_episode(task, env_seed=2), task, expert_seed=9, steps=40)
    assert first.shape == (40, 7) and np.all(np.abs(first) <= 1.0)
    env = fresh_episode(task, env_seed=2)
    start = robosuite_sim.get_sim_state(env)
    np.testing.assert_array_equal(first, actions_of(env, task, expert_seed=9, steps=40))
    robosuite_sim.set_sim_state(env, start)
    assert not np.allclose(first, actions_of(env, task, expert_seed=10, steps=40), atol=1e-3)


def test_styles_vary_between_episodes() -> None:
    rng = np.random.default_rng(0)
    styles = [experts.Style.draw(experts.KNOBS["square"], rng) for _ in range(20)]
    knobs = experts.KNOBS["square"]
    gains = [s.gain for s in styles]
    assert len(set(gains)) == 20 and all(knobs.gain[0] <= g <= knobs.gain[1] for g in gains)
    assert all(np.linalg.norm(s.approach_offset) <= knobs.approach_offset for s in styles)
    assert all(abs(s.yaw_jitter) <= math.radians(knobs.yaw_jitter_deg) for s in styles)


def test_act_before_reset_and_unknown_task_are_clear_errors() -> None:
    expert = experts.make_expert("lift", np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="reset"):
        expert.act(object())
    with pytest.raises(ValueError, match="no scripted expert for task 'hopper'"):
        experts.make_expert("hopper", np.random.default_rng(0))


def test_gripper_down_matches_robosuites_start_pose() -> None:
    env = fresh_episode("lift", env_seed=0)
    _, rotation = experts.grip_site(env)
    error = experts.rotation_vector(experts.gripper_down(experts.FINGER_START_YAW) @ rotation.T)
    assert np.linalg.norm(error) < math.radians(12.0)  # the start pose is tilted by about 9 degrees
    assert experts.yaw_error(rotation, experts.FINGER_START_YAW) < math.radians(5.0)


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.5, math.pi - 1e-4])
def test_rotation_vector_inverts_axis_angle(angle: float) -> None:
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    recovered = experts.rotation_vector(rotation)
    if angle > 3.0:  # axis and -axis give the same rotation at pi
        recovered = recovered * np.sign(recovered @ axis)
    np.testing.assert_allclose(recovered, axis * angle, atol=1e-3)
