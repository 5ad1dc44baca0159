"""MuJoCo medium data sets: rollout recording, Minari round trip, corrupt files, offline remote, SB3 path."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from adpo_bench.datasets import MAKERS, DatasetError, behaviour, load_transitions
from adpo_bench.datasets.minari_io import dataset_dir
from adpo_bench.datasets.mujoco_medium import (
    DATASET_IDS,
    collect_episodes,
    load_remote_medium,
    make_medium,
    write_medium,
)
from adpo_bench.tasks.mujoco import D4RL_SCORES


@pytest.fixture
def data_root(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("ADPO_BENCH_DATA", str(tmp_path))
    return tmp_path


def random_policy(act_dim: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1.0, 1.0, (len(obs), act_dim))


def write_tiny_hopper(root: Path, n_transitions: int = 300) -> dict:
    episodes = collect_episodes("Hopper-v5", random_policy(3), n_transitions, n_envs=3, seed=0, progress=False)
    return write_medium("hopper", episodes, behaviour={"algorithm": "random"}, rollout={"seed": 0}, root=root)


def test_collect_records_whole_episodes() -> None:
    episodes = collect_episodes("Hopper-v5", random_policy(3), 500, n_envs=4, seed=1, progress=False)
    assert sum(len(ep.actions) for ep in episodes) >= 500
    for ep in episodes:
        steps = len(ep.actions)
        assert ep.observations.shape == (steps + 1, 11) and ep.actions.shape == (steps, 3)
        assert ep.terminations[-1] or ep.truncations[-1]
        assert not (ep.terminations[:-1] | ep.truncations[:-1]).any()
    assert [ep.seed for ep in episodes[:4]].count(None) < 4  # first episodes carry their env's seed


def test_collect_keeps_truncations_and_final_observations() -> None:
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1.0, 1.0, (1000, 6))
    step = iter(range(1000))

    def replayed(obs: np.ndarray) -> np.ndarray:
        return np.repeat(actions[next(step)][None], len(obs), axis=0)

    episodes = collect_episodes("HalfCheetah-v5", replayed, 100, n_envs=1, seed=9, max_episode_steps=50, progress=False)
    assert [len(ep.actions) for ep in episodes] == [50, 50]
    assert all(ep.truncations[-1] and not ep.terminations.any() for ep in episodes)
    raw = gym.make("HalfCheetah-v5", max_episode_steps=50)
    raw.reset(seed=9)
    for action in actions[:50]:
        last, *_ = raw.step(action)
    np.testing.assert_allclose(episodes[0].observations[-1], last.astype(np.float32))
    assert not np.allclose(episodes[0].observations[-1], episodes[1].observations[0])


def test_tiny_dataset_round_trips_through_minari(data_root: Path) -> None:
    manifest = write_tiny_hopper(data_root)
    transitions = load_transitions(DATASET_IDS["hopper"])
    n = len(transitions)
    assert n == manifest["total_steps"] >= 300
    assert transitions.observations.shape == transitions.next_observations.shape == (n, 11)
    assert transitions.actions.shape == (n, 3) and transitions.rewards.shape == (n,)
    assert transitions.episode_lengths.sum() == n
    ends = np.cumsum(transitions.episode_lengths) - 1
    assert (transitions.terminations | transitions.truncations)[ends].all()
    data = manifest["provenance"]["data"]
    assert data["mean_return"] == pytest.approx(transitions.episode_returns.mean())
    metadata = json.loads((dataset_dir(DATASET_IDS["hopper"]) / "data" / "metadata.json").read_text())
    assert '"id": "Hopper-v5"' in metadata["env_spec"]
    assert (metadata["ref_min_score"], metadata["ref_max_score"]) == D4RL_SCORES["hopper"]


def test_truncated_hdf5_is_a_dataset_error(data_root: Path) -> None:
    write_tiny_hopper(data_root)
    path = dataset_dir(DATASET_IDS["hopper"]) / "data" / "main_data.hdf5"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match="corrupt"):
        load_transitions(DATASET_IDS["hopper"])
    with pytest.raises(DatasetError, match="cannot be read|could not be fetched"):
        load_transitions(DATASET_IDS["hopper"], verify=False)


def test_garbage_hdf5_without_manifest_is_a_dataset_error(data_root: Path) -> None:
    write_tiny_hopper(data_root)
    folder = dataset_dir(DATASET_IDS["hopper"])
    (folder / "adpo_bench.json").unlink()
    (folder / "data" / "main_data.hdf5").write_bytes(b"not an hdf5 file" * 64)
    with pytest.raises(DatasetError):
        load_transitions(DATASET_IDS["hopper"])


def test_remote_medium_offline_is_a_prompt_dataset_error(data_root: Path) -> None:
    start = time.monotonic()
    with pytest.raises(DatasetError, match="mujoco/hopper/medium-v0"):
        load_remote_medium("hopper")
    assert time.monotonic() - start < 10.0


def test_unknown_task_is_rejected(data_root: Path) -> None:
    with pytest.raises(ValueError, match="ant"):
        load_remote_medium("ant")
    with pytest.raises(ValueError, match="ant"):
        make_medium("ant")


def test_makers_are_registered() -> None:
    for task in ("hopper", "walker2d", "halfcheetah"):
        maker = MAKERS[f"{task}-medium"]
        assert (maker.dataset_id, maker.task) == (DATASET_IDS[task], task)
        assert f"stopped at return {behaviour.MEDIUM_TARGETS[task]:.0f} " in maker.description


def test_missing_sb3_names_the_extra(data_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(behaviour.BehaviourDependencyError, match=r"pip install 'adpo-bench\[behaviour\]'"):
        behaviour.train_behaviour("hopper", data_root)
    with pytest.raises(ImportError, match="adpo-bench"):
        make_medium("hopper", data_root, n_transitions=10)


def test_behaviour_info_round_trips() -> None:
    info = behaviour.BehaviourInfo("hopper", "Hopper-v5", "SAC", "2.x", 0, 1200.0, 100, evaluations=[(50, 1300.0, 5.0)])
    again = behaviour.BehaviourInfo.from_dict(json.loads(json.dumps(info.to_dict())))
    assert again == info and again.reached_target and again.eval_return == 1300.0
    info.evaluations.append((100, 900.0, 5.0))
    assert info.eval_return == 900.0 and not info.reached_target
    info.policy_eval = info.evaluations[0]
    assert info.eval_return == 1300.0 and info.reached_target


@pytest.mark.slow
def test_behaviour_training_resumes_and_feeds_the_maker(data_root: Path) -> None:
    pytest.importorskip("stable_baselines3")
    budget = {"max_steps": 400, "eval_every": 200, "eval_episodes": 1, "save_every": 100, "progress": False}
    sac_kwargs = {"learning_starts": 100}
    partial = behaviour.train_behaviour("hopper", data_root, stop_after=250, sac_kwargs=sac_kwargs, **budget)
    assert not partial.finished and partial.steps_trained == 250
    assert (behaviour.behaviour_dir("hopper", data_root) / behaviour.CHECKPOINT).exists()
    done = behaviour.train_behaviour("hopper", data_root, **budget)
    assert done.finished and done.steps_trained == 400 and done.resumed == 1
    assert [steps for steps, _, _ in done.evaluations] == [200, 400]
    assert not done.reached_target and done.policy_eval == max(done.evaluations, key=lambda e: e[1])
    assert not (behaviour.behaviour_dir("hopper", data_root) / behaviour.REPLAY_BUFFER).exists()
    manifest = make_medium("hopper", data_root, n_transitions=200, n_envs=2, progress=False)
    provenance = manifest["provenance"]
    assert provenance["behaviour"]["steps_trained"] == 400 and provenance["behaviour"]["policy_sha256"]
    assert len(load_transitions(DATASET_IDS["hopper"], root=data_root)) >= 200


def test_a_behaviour_run_of_another_seed_is_not_resumed(data_root: Path) -> None:
    pytest.importorskip("stable_baselines3")
    folder = behaviour.behaviour_dir("halfcheetah", data_root)
    folder.mkdir(parents=True)
    started = behaviour.BehaviourInfo("halfcheetah", "HalfCheetah-v5", "SAC", "2.x", 0, 4000.0, 1000, steps_trained=50)
    (folder / behaviour.PROGRESS).write_text(json.dumps(started.to_dict()))
    assert behaviour.behaviour_seed("halfcheetah") == 1 and behaviour.behaviour_seed("walker2d") == 0
    with pytest.raises(ValueError, match="holds the behaviour policy of seed 0, not 1: move it away"):
        behaviour.train_behaviour("halfcheetah", data_root, seed=1)
