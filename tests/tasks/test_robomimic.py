"""The robomimic tasks on robosuite: dims, observation conventions, success, exact state restore, quiet import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from adpo_bench import registry
from adpo_bench.tasks import robosuite_sim
from adpo_bench.tasks.base import Normalization
from adpo_bench.tasks.robomimic import ACT_DIM, RobomimicChunkedEnv, RobomimicVectorEnv

pytest.importorskip("robosuite")

DIMS = {"lift": 19, "can": 23, "square": 23}
HORIZONS = {"lift": 300, "can": 300, "square": 400}


def identity(task: str) -> Normalization:
    return Normalization.identity(DIMS[task], ACT_DIM)


@pytest.mark.parametrize("task", sorted(DIMS))
def test_task_builds_resets_and_steps_with_its_dims(task: str):
    spec = registry.tasks.get(task)
    assert (spec.obs_dim, spec.act_dim, spec.act_steps) == (DIMS[task], 7, 4)
    assert spec.max_episode_steps == HORIZONS[task] and spec.gamma == 0.999
    assert spec.score_metric == "success_rate" and spec.has_success and spec.missing() is None
    env = spec.make_env(2, 0, identity(task))
    try:
        obs, _ = env.reset()
        assert obs.shape == (2, DIMS[task]) and obs.dtype == np.float32
        chunk = np.random.default_rng(0).uniform(-1, 1, (2, 4, 7))
        obs, reward, terminated, truncated, info = env.step(chunk)
        assert obs.shape == (2, DIMS[task])
        assert reward.shape == (2,) and not terminated.any() and not truncated.any()
        assert info["env_steps"].tolist() == [4, 4] and not info["success"].any()
    finally:
        env.close()


@pytest.mark.parametrize("task", ["lift", "can"])
def test_observation_follows_robosuite_14_conventions(task: str):
    """Absolute parts equal robosuite's own observables; relative parts are robosuite <= 1.4's."""
    layout = robosuite_sim.LAYOUTS[task]
    env = robosuite_sim.make_raw_env(task, seed=1)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(5):
        theirs, *_ = env.step(rng.uniform(-1, 1, 7))
    ours = robosuite_sim.named_observations(env, layout)
    absolute = [k for k, _ in layout.obs_keys if "_to_" not in k]
    for key in absolute:
        np.testing.assert_array_equal(ours[key], theirs[key])
    if task == "lift":  # robosuite 1.5 flipped the sign: cube - eef
        np.testing.assert_allclose(ours["gripper_to_cube_pos"], -theirs["gripper_to_cube_pos"])
        np.testing.assert_allclose(ours["gripper_to_cube_pos"], ours["robot0_eef_pos"] - ours["cube_pos"])
    else:  # the can's pose in the gripper frame, recomputed from this step's poses (1.5 lags a sub-step)
        np.testing.assert_allclose(ours["Can_to_robot0_eef_pos"], theirs["Can_to_robot0_eef_pos"], atol=1e-3)
        eef_pos, eef_quat = robosuite_sim.eef_pose(env)
        import robosuite.utils.transform_utils as T

        in_world = T.pose2mat((eef_pos, eef_quat)) @ T.pose2mat(
            (ours["Can_to_robot0_eef_pos"], ours["Can_to_robot0_eef_quat"])
        )
        np.testing.assert_allclose(in_world[:3, 3], ours["Can_pos"], atol=1e-9)
    flat = robosuite_sim.observation(env, layout)
    assert flat.shape == (layout.obs_dim,)
    np.testing.assert_array_equal(flat[:3], ours["robot0_eef_pos"])
    env.close()


def test_episode_without_success_reports_none():
    env = RobomimicChunkedEnv("lift", identity("lift"), max_episode_steps=12)
    env.reset(seed=0)
    infos = [env.step(np.zeros((4, 7)))[4] for _ in range(3)]
    assert [i["env_steps"] for i in infos] == [4, 4, 4]
    assert "success" not in infos[0] and infos[-1]["success"] is False
    env.close()


def test_success_needs_a_whole_successful_chunk():
    env = RobomimicChunkedEnv("lift", identity("lift"), max_episode_steps=8)
    env.reset(seed=0)
    env._best_chunk = 0.75  # three of four steps successful: not a success
    assert env.step(np.zeros((4, 7)))[4] == {"env_steps": 4}
    env._best_chunk = 1.0
    assert env.step(np.zeros((4, 7)))[4]["success"] is True
    env.close()


@pytest.mark.parametrize("task", sorted(DIMS))
def test_state_restore_continues_exactly_in_another_env(task: str):
    rng = np.random.default_rng(3)
    chunks = rng.uniform(-1, 1, (12, 2, 4, 7))
    first = RobomimicVectorEnv(task, 2, 5, identity(task), max_episode_steps=24)
    first.reset()
    for chunk in chunks[:4]:
        first.step(chunk)
    state = first.get_state()
    expected = [first.step(chunk) for chunk in chunks[4:]]
    first.close()

    second = RobomimicVectorEnv(task, 2, 99, identity(task), max_episode_steps=24)
    second.set_state(state)  # never reset or stepped, as the envs of a resumed cell
    for chunk, want in zip(chunks[4:], expected, strict=True):
        got = second.step(chunk)
        for a, b in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(got[4]["final_obs"], want[4]["final_obs"])
        np.testing.assert_array_equal(got[4]["success"], want[4]["success"])
    second.close()


def test_same_seed_same_episode_and_different_seed_differs():
    def first_obs(seed: int) -> np.ndarray:
        env = RobomimicChunkedEnv("can", identity("can"))
        obs, _ = env.reset(seed=seed)
        env.close()
        return obs

    np.testing.assert_array_equal(first_obs(4), first_obs(4))
    assert not np.array_equal(first_obs(4), first_obs(5))


def test_robosuite_prints_nothing():
    code = (
        "from adpo_bench import registry; from adpo_bench.tasks.base import Normalization;"
        "env = registry.tasks.get('lift').make_env(1, 0, Normalization.identity(19, 7)); env.reset(); env.close()"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout == "" and result.stderr == ""
