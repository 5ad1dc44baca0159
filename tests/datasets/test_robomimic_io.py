"""robomimic-layout demonstrations: writer, reader, robosuite 1.5's object order, data sets by id and by path."""

from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from adpo_bench.datasets.loading import load_demonstrations
from adpo_bench.datasets.minari_io import DatasetError, check_intact, data_root, read_manifest
from adpo_bench.datasets.robomimic_io import (
    ChunkedWriter,
    Demonstration,
    dataset_path,
    make_dataset,
    object_v15_to_v14,
    read_demonstrations,
    read_robomimic,
    stack_observations,
    write_robomimic,
)
from adpo_bench.fileio import file_sha256
from adpo_bench.tasks import robosuite_sim
from adpo_bench.tasks.robosuite_sim import LAYOUTS

ENV_KWARGS = {"robots": ["Panda"], "control_freq": 20, "reward_shaping": False}
TASKS = sorted(LAYOUTS)


def demonstration(task: str, steps: int, rng: np.random.Generator) -> Demonstration:
    layout = LAYOUTS[task]
    observations = {key: rng.normal(size=(steps + 1, size)) for key, size in layout.obs_keys}
    observations["robot0_joint_pos"] = rng.normal(size=(steps + 1, 7))
    rewards = np.zeros(steps)
    rewards[steps // 2] = 1.0
    return Demonstration(
        observations, rng.uniform(-1, 1, (steps, 7)), rewards, rng.normal(size=(steps, 32)), "<mujoco/>"
    )


def flat(task: str, named: dict[str, np.ndarray]) -> np.ndarray:
    """The task's observation by hand: the named parts in robosuite <= 1.4's order."""
    return np.concatenate([named[key] for key, _ in LAYOUTS[task].obs_keys], axis=-1)


def write(path: Path, task: str, episodes: list[Demonstration]) -> str:
    return write_robomimic(path, episodes, task=task, env_version="1.5.2", env_kwargs=ENV_KWARGS, provenance={"t": 1})


def v15_object(task: str, named: dict[str, np.ndarray]) -> np.ndarray:
    """What robosuite 1.5 concatenates into object-state, written out per task from its source."""
    if task == "lift":
        return np.concatenate([named["cube_pos"], named["cube_quat"], -named["gripper_to_cube_pos"]], axis=-1)
    obj = LAYOUTS[task].object_name
    keys = [f"{obj}_to_robot0_eef_pos", f"{obj}_to_robot0_eef_quat", f"{obj}_pos", f"{obj}_quat"]
    return np.concatenate([named[key] for key in keys], axis=-1)


def write_like_robomimic(
    path: Path,
    task: str,
    episodes: list[dict[str, np.ndarray]],
    *,
    env_version: str | None,
    object_vector: str | None = "v14",
    named_keys: str | None = None,
    data_attrs: dict | None = None,
) -> None:
    """A file as robomimic's scripts lay it out, made with h5py alone (robot keys, extras, ``object``
    in robosuite <= 1.4's or 1.5's order and/or the named object keys with that version's sign)."""
    layout = LAYOUTS[task]
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, named in enumerate(episodes):
            steps = len(named["robot0_eef_pos"]) - 1
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = steps
            demo.attrs["model_file"] = "<mujoco model='x'/>"
            demo["actions"] = np.linspace(-1, 1, steps * 7).reshape(steps, 7) + i
            demo["rewards"] = np.arange(steps, dtype=np.float64) / 100 + i
            demo["dones"] = np.eye(1, steps, steps - 1, dtype=np.int64)[0]
            demo["states"] = np.zeros((steps, 45))
            keys = {key: named[key] for key, _ in layout.obs_keys if key not in dict(layout.object_keys)}
            keys["robot0_joint_pos"] = np.ones((steps + 1, 7))
            keys["robot0_gripper_qvel"] = np.ones((steps + 1, 2))
            if object_vector == "v14":
                keys["object"] = np.concatenate([named[key] for key, _ in layout.object_keys], axis=-1)
            elif object_vector == "v15":
                keys["object"] = v15_object(task, named)
            if named_keys is not None:
                keys.update({key: named[key] for key, _ in layout.object_keys})
                if named_keys == "v15" and task == "lift":
                    keys["gripper_to_cube_pos"] = -named["gripper_to_cube_pos"]
            for key, value in keys.items():
                demo[f"obs/{key}"] = value[:-1]
                demo[f"next_obs/{key}"] = value[1:]
            total += steps
        data.attrs["total"] = total
        meta = {"env_name": layout.env_name, "type": 1, "env_kwargs": {"robots": ["Panda"]}}
        if env_version is not None:
            meta["env_version"] = env_version
        data.attrs["env_args"] = json.dumps(meta, indent=4)
        for key, value in (data_attrs or {}).items():
            data.attrs[key] = value
        names = [f"demo_{i}" for i in range(len(episodes))]
        f["mask/train"] = np.array(names[1:], dtype="S")
        f["mask/valid"] = np.array(names[:1], dtype="S")


def named_episodes(task: str, lengths: list[int], seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [{key: rng.normal(size=(n + 1, size)) for key, size in LAYOUTS[task].obs_keys} for n in lengths]


# --- writer -> reader ---------------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_round_trip_keeps_values_order_and_boundaries(tmp_path: Path, task: str):
    rng = np.random.default_rng(3)
    episodes = [demonstration(task, n, rng) for n in (5, 1, 8)]
    path = tmp_path / "low_dim.hdf5"
    write(path, task, episodes)

    data = read_robomimic(path)
    assert data.metadata["task"] == task and data.metadata["object_order"] == "robosuite<=1.4"
    assert data.episode_lengths.tolist() == [5, 1, 8] and len(data) == 14
    assert data.observations.shape == (14, LAYOUTS[task].obs_dim) and data.observations.dtype == np.float32
    whole = [flat(task, ep.observations) for ep in episodes]
    np.testing.assert_array_equal(data.observations, np.concatenate([w[:-1] for w in whole]).astype(np.float32))
    np.testing.assert_array_equal(data.next_observations, np.concatenate([w[1:] for w in whole]).astype(np.float32))
    np.testing.assert_array_equal(data.actions, np.concatenate([ep.actions for ep in episodes]).astype(np.float32))
    np.testing.assert_array_equal(data.rewards, np.concatenate([ep.rewards for ep in episodes]))
    assert np.flatnonzero(data.truncations).tolist() == [4, 5, 13] and not data.terminations.any()

    with h5py.File(path) as f:  # robomimic's own attributes and keys, and ours
        meta = json.loads(f["data"].attrs["env_args"])
        assert meta == {"env_name": LAYOUTS[task].env_name, "env_version": "1.5.2", "type": 1, "env_kwargs": ENV_KWARGS}
        assert f["data"].attrs["total"] == 14 and f["data"].attrs["object_order"] == "robosuite<=1.4"
        demo = f["data/demo_2"]
        assert demo.attrs["num_samples"] == 8 and demo.attrs["model_file"] == "<mujoco/>"
        assert demo["dones"][()].tolist() == [0, 0, 0, 0, 1, 0, 0, 1]  # success state and last step
        np.testing.assert_array_equal(demo["states"][()], episodes[2].states)
        np.testing.assert_array_equal(
            demo["next_obs/robot0_joint_pos"][()], episodes[2].observations["robot0_joint_pos"][1:]
        )
        object_keys = [key for key, _ in LAYOUTS[task].object_keys]
        expected_object = np.concatenate([episodes[2].observations[k] for k in object_keys], axis=1)
        np.testing.assert_array_equal(demo["obs/object"][()], expected_object[:-1])
        train = {name.decode() for name in f["mask/train"][()]}
        valid = {name.decode() for name in f["mask/valid"][()]}
        assert train | valid == {"demo_0", "demo_1", "demo_2"} and not train & valid


def test_written_demonstrations_read_back_as_written(tmp_path: Path):
    episodes = [demonstration("can", n, np.random.default_rng(n)) for n in (3, 4)]
    write(tmp_path / "a.hdf5", "can", episodes)
    back = read_demonstrations(tmp_path / "a.hdf5")
    for ours, theirs in zip(episodes, back, strict=True):
        assert sorted(theirs.observations) == sorted(ours.observations)
        for key, value in ours.observations.items():
            np.testing.assert_array_equal(theirs.observations[key], value)
        np.testing.assert_array_equal(theirs.actions, ours.actions)
        np.testing.assert_array_equal(theirs.states, ours.states)
        assert theirs.model_file == ours.model_file


def test_writer_is_deterministic_atomic_and_checks_shapes(tmp_path: Path):
    episodes = [demonstration("lift", 6, np.random.default_rng(0))]
    first, second = tmp_path / "a" / "low_dim.hdf5", tmp_path / "b" / "low_dim.hdf5"
    sha = write(first, "lift", episodes)
    time.sleep(1.1)  # HDF5 stamps objects with seconds unless told not to
    assert write(second, "lift", episodes) == sha == file_sha256(first)
    before = file_sha256(first)
    broken = Demonstration(dict(episodes[0].observations), episodes[0].actions, episodes[0].rewards)
    broken.observations["cube_quat"] = broken.observations["cube_quat"][:, :3]
    with pytest.raises(ValueError, match="cube_quat"):
        write(first, "lift", [broken])
    assert file_sha256(first) == before and sorted(p.name for p in first.parent.iterdir()) == ["low_dim.hdf5"]


def test_stack_observations_builds_named_arrays():
    steps = [{"a": [1.0, 2.0], "b": np.array([3.0])}, {"a": [4.0, 5.0], "b": np.array([6.0])}]
    stacked = stack_observations(steps)
    assert stacked["a"].tolist() == [[1, 2], [4, 5]] and stacked["b"].shape == (2, 1)


# --- robomimic's own files ---------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_reads_a_file_laid_out_like_robomimics_own(tmp_path: Path, task: str):
    lengths = [4, 2, 3, 5, 2, 2, 2, 2, 2, 2, 3]  # 11 demos: demo_10 must come after demo_9, not after demo_1
    named = named_episodes(task, lengths)
    path = tmp_path / "low_dim_v141.hdf5"
    write_like_robomimic(path, task, named, env_version="1.4.1", object_vector="v14")

    data = read_robomimic(path)
    assert data.metadata["task"] == task and data.metadata["object_order"] == "robosuite<=1.4"
    assert data.episode_lengths.tolist() == lengths
    whole = [flat(task, ep) for ep in named]
    np.testing.assert_allclose(data.observations, np.concatenate([w[:-1] for w in whole]), rtol=1e-6)
    np.testing.assert_allclose(data.next_observations, np.concatenate([w[1:] for w in whole]), rtol=1e-6)
    np.testing.assert_allclose(data.rewards[-3:], np.arange(3) / 100 + 10)
    np.testing.assert_array_equal(np.cumsum(data.episode_lengths) - 1, np.flatnonzero(data.truncations))

    valid = read_robomimic(path, task, filter_key="valid")
    assert valid.episode_lengths.tolist() == [4]
    np.testing.assert_array_equal(valid.observations, data.observations[:4])


@pytest.mark.parametrize("task", TASKS)
def test_robosuite_15_object_order_is_converted_to_14(tmp_path: Path, task: str):
    named = named_episodes(task, [6, 3], seed=1)
    expected = np.concatenate([flat(task, ep)[:-1] for ep in named])
    assert not np.allclose(v15_object(task, named[0]), flat(task, named[0])[:, 9:])  # the orders do differ

    by_version = tmp_path / "v15.hdf5"
    write_like_robomimic(by_version, task, named, env_version="1.5.2", object_vector="v15")
    data = read_robomimic(by_version)
    assert data.metadata["object_order"] == "robosuite>=1.5"
    np.testing.assert_allclose(data.observations, expected, rtol=1e-6)

    by_attribute = tmp_path / "v15_attr.hdf5"
    write_like_robomimic(
        by_attribute,
        task,
        named,
        env_version="1.4.1",
        object_vector="v15",
        data_attrs={"object_order": "robosuite>=1.5"},
    )
    np.testing.assert_allclose(read_robomimic(by_attribute).observations, expected, rtol=1e-6)

    named_v15 = tmp_path / "v15_named.hdf5"  # named keys only: lift's relative term has 1.5's sign there too
    write_like_robomimic(named_v15, task, named, env_version="1.5.2", object_vector=None, named_keys="v15")
    np.testing.assert_allclose(read_robomimic(named_v15).observations, expected, rtol=1e-6)

    ours = tmp_path / "ours.hdf5"  # recorded with robosuite 1.5 but in <= 1.4's order, and saying so
    write_like_robomimic(
        ours, task, named, env_version="1.5.2", object_vector="v14", data_attrs={"object_order": "robosuite<=1.4"}
    )
    np.testing.assert_allclose(read_robomimic(ours).observations, expected, rtol=1e-6)


def test_object_v15_to_v14_permutes_and_flips():
    can = np.arange(14.0)
    assert object_v15_to_v14(can, "can").tolist() == list(range(7, 14)) + list(range(7))
    lift = np.arange(10.0)
    assert object_v15_to_v14(lift, "lift").tolist() == list(range(7)) + [-7.0, -8.0, -9.0]
    assert object_v15_to_v14(np.stack([can, can + 1]), "square").shape == (2, 14)
    with pytest.raises(ValueError, match="14 values"):
        object_v15_to_v14(np.zeros(10), "can")


def _drop(key: str):
    def edit(f: h5py.File) -> None:
        del f[key]

    return edit


def _set_env_name(name: str):
    def edit(f: h5py.File) -> None:
        meta = json.loads(f["data"].attrs["env_args"])
        f["data"].attrs["env_args"] = json.dumps({**meta, "env_name": name})

    return edit


def _resize(key: str, columns: int):
    def edit(f: h5py.File) -> None:
        rows = f[key].shape[0]
        del f[key]
        f[key] = np.zeros((rows, columns))

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_drop("data"), "no 'data' group"),
        (_drop("data/demo_1/obs/robot0_eef_quat"), "data/demo_1/obs/robot0_eef_quat is missing"),
        (_drop("data/demo_0/obs/object"), "neither 'object' nor the object keys"),
        (_drop("data/demo_0/next_obs"), "data/demo_0/next_obs is missing"),
        (_drop("data/demo_0/actions"), "data/demo_0/actions is missing"),
        (_resize("data/demo_0/obs/object", 14), "obs/object has shape (4, 14), expected (4, 10)"),
        (_resize("data/demo_1/actions", 12), "actions has shape (2, 12), expected (2, 7)"),
        (_set_env_name("TwoArmTransport"), "holds 'TwoArmTransport' demonstrations; known environments: Lift (lift)"),
    ],
)
def test_a_file_not_in_the_layout_gets_a_one_line_error(tmp_path: Path, edit, message: str):
    path = tmp_path / "x.hdf5"
    write_like_robomimic(path, "lift", named_episodes("lift", [4, 2]), env_version="1.4.1")
    with h5py.File(path, "r+") as f:
        edit(f)
    with pytest.raises(DatasetError) as err:
        read_robomimic(path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_wrong_task_text_file_and_missing_file_are_refused(tmp_path: Path):
    path = tmp_path / "lift.hdf5"
    write_like_robomimic(path, "lift", named_episodes("lift", [3]), env_version="1.4.1")
    with pytest.raises(DatasetError, match="holds 'Lift' demonstrations, not can's"):
        read_robomimic(path, "can")
    text = tmp_path / "notes.hdf5"
    text.write_text("not hdf5\n")
    for bad, message in ((text, "not a readable HDF5 file"), (tmp_path / "gone.hdf5", "no such file")):
        with pytest.raises(DatasetError, match=message) as err:
            load_demonstrations(str(bad))
        assert "\n" not in str(err.value)


# --- the project's data sets, by id and by path ---------------------------------------------------------
def test_project_data_set_is_found_by_id_and_refused_when_corrupt(tmp_path: Path):
    episodes = [demonstration("lift", n, np.random.default_rng(n)) for n in (4, 6)]
    source = "robomimic/lift/tiny"
    manifest = make_dataset(source, episodes, env_version="1.5.2", env_kwargs=ENV_KWARGS, provenance={"by": "test"})
    path = data_root() / "robomimic" / "lift" / "tiny" / "low_dim.hdf5"
    assert dataset_path(source) == path and path.is_file()
    assert manifest == read_manifest(source) and manifest["sha256"] == file_sha256(path)
    assert (manifest["total_episodes"], manifest["total_steps"], manifest["provenance"]) == (2, 10, {"by": "test"})

    data = load_demonstrations(source)
    assert data.metadata["dataset_id"] == source and data.metadata["manifest"]["sha256"] == manifest["sha256"]
    np.testing.assert_array_equal(data.actions, np.concatenate([ep.actions for ep in episodes]).astype(np.float32))

    with h5py.File(path, "r+") as f:  # still a valid file, but not the one the manifest recorded
        f["data/demo_0/actions"][0, 0] = 0.5
    with pytest.raises(DatasetError, match="corrupt: sha256") as err:
        load_demonstrations(source)
    assert "\n" not in str(err.value)
    with pytest.raises(DatasetError, match="corrupt"):
        check_intact(source, manifest)
    assert load_demonstrations(source, verify=False).actions[0, 0] == 0.5
    (path.parent / "adpo_bench.json").unlink()  # a making killed between the file and its manifest
    with pytest.raises(DatasetError, match="has no manifest"):
        load_demonstrations(source)


def test_unknown_or_unsafe_ids_and_unmade_data_sets_are_refused():
    with pytest.raises(DatasetError, match="make it with `adpo-bench data make`"):
        load_demonstrations("robomimic/can/never-made")
    for bad in ("robomimic/../../etc", "robomimic/lift/..", "robomimic/reach/mh", "robomimic/lift/a/b"):
        with pytest.raises(DatasetError, match="robomimic/<task>/<name>|the name must be"):
            load_demonstrations(bad)


def test_a_plain_path_reads_any_robomimic_file(tmp_path: Path):
    path = tmp_path / "downloads" / "low_dim_v141.hdf5"
    path.parent.mkdir()
    named = named_episodes("square", [3, 5])
    write_like_robomimic(path, "square", named, env_version="1.4.1")
    data = load_demonstrations(str(path))
    assert data.metadata["task"] == "square" and data.metadata["dataset_id"] == str(path)
    assert data.metadata["manifest"]["sha256"] == file_sha256(path) and data.episode_lengths.tolist() == [3, 5]


def test_chunked_writer_resumes_and_matches_one_shot(tmp_path: Path):
    rng = np.random.default_rng(5)
    episodes = [demonstration("can", n, rng) for n in (3, 5, 2, 4, 6)]
    target = tmp_path / "robomimic" / "can" / "mh" / "low_dim.hdf5"

    def writer(**kwargs) -> ChunkedWriter:
        return ChunkedWriter(target, task="can", env_version="1.5.2", env_kwargs=kwargs or ENV_KWARGS)

    first = writer()
    assert first.episodes_done == 0
    first.add(episodes[:2])
    first.add(episodes[2:3])
    (first.folder / ".chunk_00002.hdf5.999.tmp").write_bytes(b"torn by a kill")  # a chunk that never finished

    resumed = writer()  # a new process after the kill
    assert resumed.episodes_done == 3 and not target.exists()
    assert writer(**{**ENV_KWARGS, "robots": ("Panda",)}).episodes_done == 3  # the same settings once in JSON
    with pytest.raises(DatasetError, match="made with other settings"):
        writer(control_freq=10).add(episodes[3:])
    resumed.add(episodes[3:])
    sha = resumed.finish(provenance={"t": 1})

    one_shot = tmp_path / "one_shot.hdf5"
    assert sha == file_sha256(target) == write(one_shot, "can", episodes)  # byte for byte the same file
    assert not resumed.folder.exists()


# --- robosuite's own observations -------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_robosuite_object_state_converts_to_its_named_keys_in_14_order(task: str):
    """robosuite 1.5's object-state, converted, equals its own named keys in <= 1.4's order and signs."""
    pytest.importorskip("robosuite")
    layout = LAYOUTS[task]
    env = robosuite_sim.make_raw_env(task, seed=2)
    rng = np.random.default_rng(2)
    observations = [env.reset()] + [env.step(rng.uniform(-1, 1, 7))[0] for _ in range(4)]
    for obs in observations:
        assert obs["object-state"].shape == (layout.object_dim,)
        converted = object_v15_to_v14(obs["object-state"], task)
        named = {key: np.asarray(obs[key], dtype=np.float64) for key, _ in layout.object_keys}
        if task == "lift":  # <= 1.4's meaning, from robosuite's absolute observables alone
            named["gripper_to_cube_pos"] = obs["robot0_eef_pos"] - obs["cube_pos"]
        np.testing.assert_allclose(converted, np.concatenate([named[k] for k, _ in layout.object_keys]), atol=1e-12)
    assert np.abs(observations[-1]["object-state"][:7]).sum() > 0  # not the all-zero relative part after reset
