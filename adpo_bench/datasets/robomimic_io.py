"""Demonstrations in robomimic's HDF5 layout: the project's writer, one reader for them and for real
robomimic low_dim files, and robosuite 1.5's object order turned back into robosuite ≤ 1.4's.

The layout is robomimic's (the v1.4.1 ``low_dim`` files): a ``data`` group with attributes ``total``
and ``env_args`` (JSON: ``env_name``, ``env_version``, ``type``, ``env_kwargs``), one group
``data/demo_N`` per demonstration with attribute ``num_samples`` (and ``model_file`` where known),
datasets ``actions (T, 7)``, ``rewards (T,)``, ``dones (T,)``, ``states (T, D)`` and groups
``obs/<key>``, ``next_obs/<key>`` of ``(T, size)`` arrays, and a ``mask`` group of filter keys
(``train``, ``valid``: lists of demo names).

Observations come out in the order of :data:`adpo_bench.tasks.robosuite_sim.LAYOUTS` (robosuite
≤ 1.4's, which robomimic's data and the DPPO reference use). The object part is taken from the
named object keys when a demo has them, else from ``object``. robosuite 1.5 changed two things
about it: PickPlace and NutAssembly put the object's pose in the gripper frame first
(``[obj_to_eef_pos, obj_to_eef_quat, obj_pos, obj_quat]``), and Lift's ``gripper_to_cube_pos``
became cube − eef (eef − cube before). A file is read as robosuite 1.5's when its ``data``
attribute ``object_order`` says ``robosuite>=1.5``, or, without that attribute, when its
``env_version`` is 1.5 or later; the project's own files are written with robosuite 1.5 installed
but in robosuite ≤ 1.4's conventions, and say so (``object_order = "robosuite<=1.4"``). robosuite
1.5 also computes the relative terms from the previous control step's object pose; that cannot be
undone from the observations and is left as recorded.

Data sets made by the project live at ``data_root()/robomimic/<task>/<name>/low_dim.hdf5`` with
the same ``adpo_bench.json`` manifest as the Minari ones; ``load_demonstrations("robomimic/lift/mh")``
(:mod:`adpo_bench.datasets.loading`) reads them, checking the manifest's sha256, and
``load_demonstrations("/path/to/low_dim.hdf5")`` reads any robomimic file.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import ArrayLike, NDArray

from adpo_bench.datasets.minari_io import (
    MANIFEST,
    DatasetError,
    Transitions,
    check_intact,
    data_file,
    data_root,
    read_manifest,
)
from adpo_bench.fileio import atomic_write_json, file_sha256
from adpo_bench.tasks.robosuite_sim import LAYOUTS, ROBOT_KEYS, ManipulationLayout

ROBOMIMIC_PREFIX = "robomimic/"
FORMAT = "robomimic-low_dim"
ACTION_DIM = 7
ROBOSUITE_ENV_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE
OBJECT_KEY = "object"
OBJECT_ORDER_ATTR = "object_order"
ORDER_V14 = "robosuite<=1.4"
ORDER_V15 = "robosuite>=1.5"
PROVENANCE_ATTR = "adpo_bench_provenance"
SUCCESS_REWARD = 1.0
VALID_FRACTION = 0.1
SPLIT_SEED = 0
SIGN_FLIPPED_IN_V15 = frozenset({"gripper_to_cube_pos"})
RELATIVE_MARK = "_to_robot0_eef"
_DEMO_NAME = re.compile(r"demo_(\d+)")
_DATASET_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_CHUNK_NAME = re.compile(r"chunk_(\d{5})\.hdf5")


@dataclass
class Demonstration:
    """One demonstration: the named observation parts at every step (``(T + 1, size)`` each, in
    robosuite ≤ 1.4's conventions), the ``(T, 7)`` actions and ``(T,)`` rewards; optionally the
    ``(T, D)`` flattened MuJoCo states before each action and the model's XML."""

    observations: dict[str, NDArray[np.float64]]
    actions: NDArray[np.float64]
    rewards: NDArray[np.float64]
    states: NDArray[np.float64] | None = None
    model_file: str | None = None

    def __len__(self) -> int:
        return len(self.actions)


def stack_observations(steps: Sequence[Mapping[str, ArrayLike]]) -> dict[str, NDArray[np.float64]]:
    """Per-step dicts of named parts (such as ``robosuite_sim.named_observations``) as one array per key."""
    if not steps:
        raise ValueError("no observations to stack")
    return {key: np.stack([np.asarray(step[key], dtype=np.float64).reshape(-1) for step in steps]) for key in steps[0]}


# --- object order ----------------------------------------------------------------------------------
def v15_object_keys(layout: ManipulationLayout) -> tuple[tuple[str, int], ...]:
    """The object keys in the order robosuite 1.5 concatenates them into ``object-state``."""
    relative = tuple(item for item in layout.object_keys if RELATIVE_MARK in item[0])
    return relative + tuple(item for item in layout.object_keys if item not in relative)


def _v15_named_to_v14(named: Mapping[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    return {key: -value if key in SIGN_FLIPPED_IN_V15 else value for key, value in named.items()}


def _split(vector: NDArray[np.float64], keys: Sequence[tuple[str, int]]) -> dict[str, NDArray[np.float64]]:
    bounds = np.cumsum([0] + [size for _, size in keys])
    return {key: vector[..., bounds[i] : bounds[i + 1]] for i, (key, _) in enumerate(keys)}


def _concat(named: Mapping[str, NDArray[np.float64]], keys: Sequence[tuple[str, int]]) -> NDArray[np.float64]:
    return np.concatenate([named[key] for key, _ in keys], axis=-1)


def object_v15_to_v14(object_state: ArrayLike, task: str) -> NDArray[np.float64]:
    """robosuite 1.5's ``object-state`` (last axis) in robosuite ≤ 1.4's order and signs."""
    layout = LAYOUTS[task]
    vector = np.asarray(object_state, dtype=np.float64)
    if vector.shape[-1] != layout.object_dim:
        raise ValueError(f"{task}'s object-state has {layout.object_dim} values, not {vector.shape[-1]}")
    return _concat(_v15_named_to_v14(_split(vector, v15_object_keys(layout))), layout.object_keys)


# --- writing -----------------------------------------------------------------------------------------
def _checked(episode: Demonstration, index: int, layout: ManipulationLayout) -> dict[str, NDArray[np.float64]]:
    """The episode's observations with ``object`` added, after checking every shape."""
    where = f"demonstration {index}"
    steps = len(episode.actions)
    if np.shape(episode.actions) != (steps, ACTION_DIM) or steps == 0:
        raise ValueError(f"{where}: actions have shape {np.shape(episode.actions)}, expected (T >= 1, {ACTION_DIM})")
    if np.shape(episode.rewards) != (steps,):
        raise ValueError(f"{where}: rewards have shape {np.shape(episode.rewards)}, expected ({steps},)")
    if episode.states is not None and (np.ndim(episode.states) != 2 or len(episode.states) != steps):
        raise ValueError(f"{where}: states have shape {np.shape(episode.states)}, expected ({steps}, D)")
    named = {key: np.asarray(value, dtype=np.float64) for key, value in episode.observations.items()}
    for key, value in named.items():
        if key == OBJECT_KEY or "/" in key or not key:
            raise ValueError(f"{where}: observation key {key!r} is reserved or not a plain name")
        if len(value) != steps + 1:
            raise ValueError(f"{where}: observation {key!r} has {len(value)} rows, expected T + 1 = {steps + 1}")
    for key, size in layout.obs_keys:
        if key not in named:
            raise ValueError(f"{where}: observation {key!r} is missing")
        if named[key].shape != (steps + 1, size):
            raise ValueError(
                f"{where}: observation {key!r} has shape {named[key].shape}, expected ({steps + 1}, {size})"
            )
    named[OBJECT_KEY] = _concat(named, layout.object_keys)
    return named


def env_args(task: str, env_version: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """robomimic's environment metadata for one of the tasks."""
    return {
        "env_name": LAYOUTS[task].env_name,
        "env_version": env_version,
        "type": ROBOSUITE_ENV_TYPE,
        "env_kwargs": dict(env_kwargs),
    }


def train_valid_split(count: int) -> tuple[list[int], list[int]]:
    """robomimic's split: a fixed random tenth of the demos for validation, the rest for training."""
    order = np.random.default_rng(SPLIT_SEED).permutation(count)
    valid = {int(i) for i in order[: int(VALID_FRACTION * count)]}
    return [i for i in range(count) if i not in valid], sorted(valid)


def _put(group: h5py.Group, name: str, values: ArrayLike, dtype: Any = np.float64) -> None:
    # no object times, so the same episodes always give the same bytes (and sha256)
    group.create_dataset(name, data=np.asarray(values, dtype=dtype), track_times=False)


def _fill(
    file: h5py.File,
    episodes: Sequence[Demonstration],
    layout: ManipulationLayout,
    meta: dict[str, Any],
    provenance: Mapping[str, Any],
) -> None:
    checked = [_checked(episode, i, layout) for i, episode in enumerate(episodes)]
    data = file.create_group("data")
    for i, (episode, named) in enumerate(zip(episodes, checked, strict=True)):
        demo = data.create_group(f"demo_{i}")
        steps = len(episode)
        # robomimic's done_mode 2 (its MH and PH files): done at success states and at the last step
        dones = np.asarray(episode.rewards, dtype=np.float64) >= SUCCESS_REWARD
        dones[-1] = True
        _put(demo, "actions", episode.actions)
        _put(demo, "rewards", episode.rewards)
        _put(demo, "dones", dones, np.int64)
        if episode.states is not None:
            _put(demo, "states", episode.states)
        for key in sorted(named):
            _put(demo, f"obs/{key}", named[key][:-1])
            _put(demo, f"next_obs/{key}", named[key][1:])
        demo.attrs["num_samples"] = steps
        if episode.model_file is not None:
            demo.attrs["model_file"] = episode.model_file
    data.attrs["total"] = int(sum(len(episode) for episode in episodes))
    data.attrs["env_args"] = json.dumps(meta, indent=4, sort_keys=True)
    data.attrs[OBJECT_ORDER_ATTR] = ORDER_V14
    data.attrs[PROVENANCE_ATTR] = json.dumps(dict(provenance), sort_keys=True)
    train, valid = train_valid_split(len(episodes))
    mask = file.create_group("mask")
    for name, members in (("train", train), ("valid", valid)):
        _put(mask, name, [f"demo_{i}" for i in members], "S")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_robomimic(
    path: str | Path,
    episodes: Sequence[Demonstration],
    *,
    task: str,
    env_version: str,
    env_kwargs: Mapping[str, Any],
    provenance: Mapping[str, Any],
) -> str:
    """Write ``episodes`` as one robomimic low_dim file, atomically; returns its sha256.

    ``env_version`` is the robosuite version the episodes were recorded with; the observations are
    written in robosuite ≤ 1.4's conventions whatever it is, and the file says so."""
    if task not in LAYOUTS:
        raise ValueError(f"unknown manipulation task {task!r} (known: {', '.join(LAYOUTS)})")
    if not episodes:
        raise ValueError("no demonstrations to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with h5py.File(tmp, "w") as file:
            _fill(file, episodes, LAYOUTS[task], env_args(task, env_version, env_kwargs), provenance)
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync(path.parent)
    return file_sha256(path)


class ChunkedWriter:
    """One robomimic file made in chunks that survive a kill.

    Each :meth:`add` writes its episodes as a complete small robomimic file, atomically, in a
    hidden folder beside the target (``.low_dim.hdf5.partial/chunk_00000.hdf5`` …), so a killed
    maker finds exactly the episodes it had finished (:attr:`episodes_done`) and makes the rest.
    :meth:`finish` writes the target from all chunks (the same bytes as :func:`write_robomimic`
    of all the episodes at once) and removes the chunks. A chunk made with other environment
    settings is refused rather than mixed in.
    """

    def __init__(self, path: str | Path, *, task: str, env_version: str, env_kwargs: Mapping[str, Any]) -> None:
        if task not in LAYOUTS:
            raise ValueError(f"unknown manipulation task {task!r} (known: {', '.join(LAYOUTS)})")
        self.path = Path(path)
        self.folder = self.path.with_name(f".{self.path.name}.partial")
        self.task, self.env_version, self.env_kwargs = task, env_version, dict(env_kwargs)

    def chunks(self) -> list[Path]:
        if not self.folder.is_dir():
            return []
        return sorted(p for p in self.folder.iterdir() if _CHUNK_NAME.fullmatch(p.name) and p.is_file())

    def _checked_chunks(self) -> list[Path]:
        expected = json.loads(json.dumps(env_args(self.task, self.env_version, self.env_kwargs)))  # as stored
        chunks = self.chunks()
        for chunk in chunks:
            found = read_env_args(chunk)
            if found != expected:
                raise DatasetError(
                    f"partial data {chunk} was made with other settings ({json.dumps(found, sort_keys=True)}); "
                    "discard it to start over"
                )
        return chunks

    @property
    def episodes_done(self) -> int:
        total = 0
        for chunk in self._checked_chunks():
            with h5py.File(chunk, "r") as file:
                total += sum(1 for name in file["data"] if _DEMO_NAME.fullmatch(name))
        return total

    def add(self, episodes: Sequence[Demonstration], progress: Mapping[str, Any] | None = None) -> None:
        """Write ``episodes`` as the next chunk; ``progress`` (JSON-able) is kept with it for :meth:`last_progress`."""
        index = len(self._checked_chunks())
        write_robomimic(
            self.folder / f"chunk_{index:05d}.hdf5",
            episodes,
            task=self.task,
            env_version=self.env_version,
            env_kwargs=self.env_kwargs,
            provenance={"chunk": index, **(progress or {})},
        )

    def last_progress(self) -> dict[str, Any] | None:
        """The ``progress`` recorded with the last finished chunk, or None before the first."""
        chunks = self._checked_chunks()
        if not chunks:
            return None
        with h5py.File(chunks[-1], "r") as file:
            return dict(json.loads(_text(file["data"].attrs[PROVENANCE_ATTR])))

    def finish(self, provenance: Mapping[str, Any]) -> str:
        """Write the target from every chunk, remove the chunks; returns the target's sha256."""
        episodes = [episode for chunk in self._checked_chunks() for episode in read_demonstrations(chunk)]
        if not episodes:
            raise DatasetError(f"no finished chunks in {self.folder} to make {self.path} from")
        sha = write_robomimic(
            self.path,
            episodes,
            task=self.task,
            env_version=self.env_version,
            env_kwargs=self.env_kwargs,
            provenance=provenance,
        )
        self.discard()
        return sha

    def discard(self) -> None:
        """Remove the chunks and the temporary files this writer leaves, and the folder once empty."""
        if not self.folder.is_dir():
            return
        for entry in self.folder.iterdir():
            ours = _CHUNK_NAME.fullmatch(entry.name) or re.fullmatch(r"\.chunk_\d{5}\.hdf5\.\d+\.tmp", entry.name)
            if ours and entry.is_file():
                entry.unlink()
        if not any(self.folder.iterdir()):
            self.folder.rmdir()


# --- reading -----------------------------------------------------------------------------------------
def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes | np.bytes_) else str(value)


def _open(path: Path) -> h5py.File:
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path} is not a readable HDF5 file ({exc})") from None


def _data_group(file: h5py.File, path: Path) -> h5py.Group:
    data = file.get("data")
    if not isinstance(data, h5py.Group):
        raise DatasetError(f"{path} is not in robomimic's layout: it has no 'data' group")
    return data


def _env_args(data: h5py.Group, path: Path) -> dict[str, Any] | None:
    if "env_args" not in data.attrs:
        return None
    try:
        meta = json.loads(_text(data.attrs["env_args"]))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: data's env_args is not JSON ({exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("env_name"), str):
        raise DatasetError(f"{path}: data's env_args names no env_name")
    return meta


def read_env_args(path: str | Path) -> dict[str, Any] | None:
    """A robomimic file's environment metadata (``data.attrs["env_args"]``), or None if it has none."""
    path = Path(path)
    with _open(path) as file:
        return _env_args(_data_group(file, path), path)


def _layout(meta: dict[str, Any] | None, task: str | None, path: Path) -> ManipulationLayout:
    if task is not None and task not in LAYOUTS:
        raise DatasetError(f"unknown manipulation task {task!r} (known: {', '.join(LAYOUTS)})")
    if meta is None:
        if task is None:
            raise DatasetError(f"{path}: data has no env_args attribute to tell its task; name the task")
        return LAYOUTS[task]
    by_env = {layout.env_name: layout for layout in LAYOUTS.values()}
    env_name = meta["env_name"]
    if env_name not in by_env:
        known = ", ".join(f"{name} ({layout.task})" for name, layout in by_env.items())
        raise DatasetError(f"{path} holds {env_name!r} demonstrations; known environments: {known}")
    if task is not None and by_env[env_name].task != task:
        raise DatasetError(f"{path} holds {env_name!r} demonstrations, not {task}'s ({LAYOUTS[task].env_name})")
    return by_env[env_name]


def _object_order(data: h5py.Group, meta: dict[str, Any] | None, path: Path) -> str:
    if OBJECT_ORDER_ATTR in data.attrs:
        order = _text(data.attrs[OBJECT_ORDER_ATTR])
        if order not in (ORDER_V14, ORDER_V15):
            raise DatasetError(f"{path}: object_order {order!r} is neither {ORDER_V14!r} nor {ORDER_V15!r}")
        return order
    version = None if meta is None else meta.get("env_version")
    if version is None:  # robomimic's files from before env_version was recorded: robosuite 1.2
        return ORDER_V14
    match = re.match(r"(\d+)\.(\d+)", str(version))
    if match is None:
        raise DatasetError(f"{path}: env_version {version!r} is not a version number")
    return ORDER_V15 if (int(match[1]), int(match[2])) >= (1, 5) else ORDER_V14


def _demo_names(file: h5py.File, data: h5py.Group, filter_key: str | None, path: Path) -> list[str]:
    if filter_key is None:
        names = [name for name in data if _DEMO_NAME.fullmatch(name)]
    else:
        mask = file.get("mask")
        if not isinstance(mask, h5py.Group) or not isinstance(mask.get(filter_key), h5py.Dataset):
            raise DatasetError(f"{path} has no filter key {filter_key!r} (mask/{filter_key})")
        names = [_text(name) for name in np.asarray(mask[filter_key][()]).reshape(-1)]
        missing = [name for name in names if not _DEMO_NAME.fullmatch(name) or name not in data]
        if missing:
            raise DatasetError(f"{path}: filter key {filter_key!r} names demos that are not there: {missing[:3]}")
    if not names:
        raise DatasetError(f"{path} holds no demonstrations (no data/demo_N groups)")
    return sorted(names, key=lambda name: int(name[5:]))


def _array(group: h5py.Group, key: str, shape: tuple[int, ...], where: str) -> NDArray[np.float64]:
    item = group.get(key)
    if not isinstance(item, h5py.Dataset):
        raise DatasetError(f"{where}/{key} is missing")
    if item.shape != shape:
        raise DatasetError(f"{where}/{key} has shape {item.shape}, expected {shape}")
    return np.asarray(item[()], dtype=np.float64)


def _flat_observations(
    demo: h5py.Group, which: str, steps: int, layout: ManipulationLayout, order: str, where: str
) -> NDArray[np.float64]:
    group = demo.get(which)
    where = f"{where}/{which}"
    if not isinstance(group, h5py.Group):
        raise DatasetError(f"{where} is missing")
    named = {key: _array(group, key, (steps, size), where) for key, size in ROBOT_KEYS}
    if all(key in group for key, _ in layout.object_keys):
        parts = {key: _array(group, key, (steps, size), where) for key, size in layout.object_keys}
    elif OBJECT_KEY in group:
        vector = _array(group, OBJECT_KEY, (steps, layout.object_dim), where)
        parts = _split(vector, v15_object_keys(layout) if order == ORDER_V15 else layout.object_keys)
    else:
        missing = [key for key, _ in layout.object_keys if key not in group]
        raise DatasetError(f"{where} has neither {OBJECT_KEY!r} nor the object keys {missing}")
    named.update(_v15_named_to_v14(parts) if order == ORDER_V15 else parts)
    return _concat(named, layout.obs_keys)


def read_robomimic(path: str | Path, task: str | None = None, *, filter_key: str | None = None) -> Transitions:
    """A robomimic low_dim file as transitions in the task's observation order, demo by demo
    (sorted by number; only the demos of ``mask/<filter_key>`` if given). Episodes end by the
    time limit of the recording: ``truncations`` is true at each demo's last step, ``terminations``
    never. The task is the file's (``env_args``' env_name) unless named; they must agree."""
    path = Path(path)
    with _open(path) as file:
        data = _data_group(file, path)
        meta = _env_args(data, path)
        layout = _layout(meta, task, path)
        order = _object_order(data, meta, path)
        names = _demo_names(file, data, filter_key, path)
        observations, next_observations, actions, rewards = [], [], [], []
        for name in names:
            demo, where = data[name], f"{path}: data/{name}"
            if not isinstance(demo, h5py.Group):
                raise DatasetError(f"{where} is not a group")
            item = demo.get("actions")
            steps = item.shape[0] if isinstance(item, h5py.Dataset) and item.ndim == 2 else 0
            if steps == 0:
                raise DatasetError(f"{where}/actions is missing or empty")
            if "num_samples" in demo.attrs and int(demo.attrs["num_samples"]) != steps:
                raise DatasetError(f"{where}: num_samples {int(demo.attrs['num_samples'])} but {steps} actions")
            actions.append(_array(demo, "actions", (steps, ACTION_DIM), where))
            rewards.append(_array(demo, "rewards", (steps,), where))
            observations.append(_flat_observations(demo, "obs", steps, layout, order, where))
            next_observations.append(_flat_observations(demo, "next_obs", steps, layout, order, where))
    lengths = np.array([len(a) for a in actions], dtype=np.int64)
    truncations = np.zeros(int(lengths.sum()), dtype=bool)
    truncations[np.cumsum(lengths) - 1] = True
    return Transitions(
        observations=np.concatenate(observations).astype(np.float32),
        next_observations=np.concatenate(next_observations).astype(np.float32),
        actions=np.concatenate(actions).astype(np.float32),
        rewards=np.concatenate(rewards),
        terminations=np.zeros(len(truncations), dtype=bool),
        truncations=truncations,
        episode_lengths=lengths,
        metadata={
            "format": FORMAT,
            "path": str(path),
            "task": layout.task,
            "env_args": meta,
            "object_order": order,
            "filter_key": filter_key,
        },
    )


def read_demonstrations(path: str | Path) -> list[Demonstration]:
    """The demonstrations of a file with named observation keys, as written (``object`` left out)."""
    path = Path(path)
    with _open(path) as file:
        data = _data_group(file, path)
        episodes = []
        for name in _demo_names(file, data, None, path):
            demo = data[name]
            obs, next_obs = demo["obs"], demo["next_obs"]
            observations = {
                key: np.concatenate([np.asarray(obs[key][()], dtype=np.float64), next_obs[key][-1:]])
                for key in obs
                if key != OBJECT_KEY
            }
            states = np.asarray(demo["states"][()], dtype=np.float64) if "states" in demo else None
            model = _text(demo.attrs["model_file"]) if "model_file" in demo.attrs else None
            episodes.append(
                Demonstration(
                    observations,
                    np.asarray(demo["actions"][()], dtype=np.float64),
                    np.asarray(demo["rewards"][()], dtype=np.float64),
                    states,
                    model,
                )
            )
    return episodes


# --- the project's data sets ---------------------------------------------------------------------------
def is_robomimic_source(source: str) -> bool:
    """Whether ``load_demonstrations`` should read ``source`` as robomimic: an id ``robomimic/…`` or an .hdf5 path."""
    return source.startswith(ROBOMIMIC_PREFIX) or source.lower().endswith((".hdf5", ".h5"))


def dataset_id(task: str, name: str) -> str:
    """The id of the project's robomimic data set ``name`` for ``task``: ``robomimic/<task>/<name>``."""
    source = f"{ROBOMIMIC_PREFIX}{task}/{name}"
    _parse_id(source)
    return source


def _parse_id(source: str) -> tuple[str, str]:
    parts = source.split("/")
    if len(parts) != 3 or parts[0] != ROBOMIMIC_PREFIX.rstrip("/") or parts[1] not in LAYOUTS:
        raise DatasetError(f"data set id {source!r} is not robomimic/<task>/<name> with a task of {', '.join(LAYOUTS)}")
    if not _DATASET_NAME.fullmatch(parts[2]):
        raise DatasetError(f"data set id {source!r}: the name must be letters, digits, '_', '.', '-'")
    return parts[1], parts[2]


def dataset_path(source: str, root: str | Path | None = None) -> Path:
    """Where the project's robomimic data set ``robomimic/<task>/<name>`` keeps its file."""
    _parse_id(source)
    return data_file(source, root)


def write_manifest(source: str, *, provenance: Mapping[str, Any], root: str | Path | None = None) -> dict[str, Any]:
    """Record a made data set's sha256, totals and provenance beside its file; returns the manifest."""
    task, _ = _parse_id(source)
    path = dataset_path(source, root)
    with _open(path) as file:
        data = _data_group(file, path)
        demos = [data[name] for name in _demo_names(file, data, None, path)]
        steps = int(sum(int(demo.attrs["num_samples"]) for demo in demos))
    manifest = {
        "dataset_id": source,
        "format": FORMAT,
        "task": task,
        "sha256": file_sha256(path),
        "total_episodes": len(demos),
        "total_steps": steps,
        "provenance": dict(provenance),
    }
    atomic_write_json(path.parent / MANIFEST, manifest)
    return manifest


def make_dataset(
    source: str,
    episodes: Sequence[Demonstration],
    *,
    env_version: str,
    env_kwargs: Mapping[str, Any],
    provenance: Mapping[str, Any],
    root: str | Path | None = None,
) -> dict[str, Any]:
    """Write a whole data set at once (file, then manifest); returns the manifest."""
    task, _ = _parse_id(source)
    write_robomimic(
        dataset_path(source, root),
        episodes,
        task=task,
        env_version=env_version,
        env_kwargs=env_kwargs,
        provenance=provenance,
    )
    return write_manifest(source, provenance=provenance, root=root)


def load_robomimic(source: str, *, root: str | Path | None = None, verify: bool = True) -> Transitions:
    """A project data set ``robomimic/<task>/<name>`` (checked against its manifest) or any robomimic file."""
    if not source.startswith(ROBOMIMIC_PREFIX):
        path = Path(source).expanduser()
        transitions = read_robomimic(path)
        transitions.metadata.update(dataset_id=str(path), manifest={"sha256": file_sha256(path)})
        return transitions
    task, _ = _parse_id(source)
    path = dataset_path(source, root)
    manifest = read_manifest(source, root)
    if manifest is None and not path.exists():
        raise DatasetError(
            f"data set {source!r} is not in {data_root(root)}; make it with `adpo-bench data make` "
            "(see `adpo-bench data list`), or pass the path of a robomimic .hdf5 file"
        )
    if verify:
        if manifest is None:
            raise DatasetError(f"data set {source!r} has no manifest (its making did not finish); remake it")
        check_intact(source, manifest, root)
    transitions = read_robomimic(path, task)
    transitions.metadata.update(dataset_id=source, manifest=manifest or {})
    return transitions
