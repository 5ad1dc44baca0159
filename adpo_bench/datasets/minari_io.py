"""Demonstration data sets in Minari's format: written by the project, read by one loader.

Data sets live under ``$ADPO_BENCH_DATA`` (default ``~/.cache/adpo_bench/datasets``) in Minari's
layout; the project's own ones carry an ``adpo_bench.json`` beside Minari's files with their
sha256 and how they were made. The same :func:`load_transitions` reads them and the data sets of
Minari's remote (``mujoco/hopper/medium-v0`` …) once downloaded.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adpo_bench.fileio import atomic_write_json, file_sha256
from adpo_bench.names import PathEscape, inside

DATA_ENV = "ADPO_BENCH_DATA"
MANIFEST = "adpo_bench.json"


class DatasetError(RuntimeError):
    """A data set that is missing, unreadable, or not what its manifest says."""


@dataclass
class Episode:
    observations: NDArray[np.float32]  # (T + 1, obs_dim)
    actions: NDArray[np.float32]  # (T, act_dim)
    rewards: NDArray[np.float64]  # (T,)
    terminations: NDArray[np.bool_]  # (T,)
    truncations: NDArray[np.bool_]  # (T,)
    seed: int | None = None


@dataclass
class Transitions:
    """A data set flattened to transitions, with episode boundaries kept."""

    observations: NDArray[np.float32]
    next_observations: NDArray[np.float32]
    actions: NDArray[np.float32]
    rewards: NDArray[np.float64]
    terminations: NDArray[np.bool_]
    truncations: NDArray[np.bool_]
    episode_lengths: NDArray[np.int64]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def episode_returns(self) -> NDArray[np.float64]:
        ends = np.cumsum(self.episode_lengths)
        return np.add.reduceat(self.rewards, ends - self.episode_lengths) if len(ends) else np.zeros(0)


def data_root(root: str | Path | None = None) -> Path:
    if root is not None:
        return Path(root)
    env = os.environ.get(DATA_ENV)
    return Path(env) if env else Path.home() / ".cache" / "adpo_bench" / "datasets"


@contextlib.contextmanager
def _minari_at(root: Path) -> Iterator[Any]:
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            import minari

            yield minari
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def dataset_dir(dataset_id: str, root: str | Path | None = None) -> Path:
    """Where a data set lives: its id (``namespace/name-vN``) as a path that must stay inside the data root."""
    try:
        return inside(data_root(root), dataset_id)
    except PathEscape as exc:
        raise DatasetError(f"data set id {dataset_id!r} cannot name a folder: {exc}") from None


def write_dataset(
    dataset_id: str,
    episodes: Sequence[Episode],
    *,
    observation_space: Any,
    action_space: Any,
    description: str,
    algorithm_name: str,
    provenance: dict[str, Any],
    env: Any = None,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    root: str | Path | None = None,
) -> dict[str, Any]:
    """Write ``episodes`` as a Minari data set; returns the manifest (with the data's sha256)."""
    from minari.data_collector import EpisodeBuffer

    base = data_root(root)
    target = dataset_dir(dataset_id, base)
    buffers = [
        EpisodeBuffer(
            id=i,
            seed=ep.seed,
            observations=np.asarray(ep.observations, dtype=np.float32),
            actions=np.asarray(ep.actions, dtype=np.float32),
            rewards=[float(r) for r in ep.rewards],
            terminations=[bool(x) for x in ep.terminations],
            truncations=[bool(x) for x in ep.truncations],
            infos={},
        )
        for i, ep in enumerate(episodes)
    ]
    with _minari_at(base) as minari:
        if target.exists():
            with contextlib.redirect_stdout(io.StringIO()):  # it prints "Dataset … deleted!"
                minari.delete_dataset(dataset_id)
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            observation_space=observation_space,
            action_space=action_space,
            algorithm_name=algorithm_name,
            author="adpo_bench",
            author_email="adpo-bench@users.noreply.github.com",
            code_permalink="https://github.com/adpo-bench/adpo_bench",
            description=description,
            ref_min_score=ref_min_score,
            ref_max_score=ref_max_score,
        )
    manifest = {
        "dataset_id": dataset_id,
        "sha256": file_sha256(data_file(dataset_id, base)),
        "total_episodes": len(episodes),
        "total_steps": int(sum(len(ep.actions) for ep in episodes)),
        "provenance": provenance,
    }
    atomic_write_json(target / MANIFEST, manifest)
    return manifest


def read_manifest(dataset_id: str, root: str | Path | None = None) -> dict[str, Any] | None:
    path = dataset_dir(dataset_id, root) / MANIFEST
    return json.loads(path.read_text()) if path.exists() else None


def data_file(dataset_id: str, root: str | Path | None = None) -> Path:
    """The HDF5 file that holds a data set's episodes."""
    if dataset_id.startswith("robomimic/"):  # the project's robomimic-layout data sets (robomimic_io.py)
        return dataset_dir(dataset_id, root) / "low_dim.hdf5"
    return dataset_dir(dataset_id, root) / "data" / "main_data.hdf5"


def check_intact(dataset_id: str, manifest: dict[str, Any], root: str | Path | None = None) -> None:
    """Raise DatasetError unless the data file is there and matches the manifest's sha256."""
    path = data_file(dataset_id, root)
    if not path.exists():
        raise DatasetError(f"data set {dataset_id!r} has lost its data file {path}; remake it")
    actual = file_sha256(path)
    if actual != manifest["sha256"]:
        raise DatasetError(
            f"data set {dataset_id!r} is corrupt: sha256 {actual[:12]}… does not match its "
            f"manifest's {manifest['sha256'][:12]}…; remake it"
        )


def load_transitions(
    dataset_id: str, *, root: str | Path | None = None, download: bool = False, verify: bool = True
) -> Transitions:
    """Load a Minari data set (local, or from Minari's remote with ``download=True``)."""
    base = data_root(root)
    target = dataset_dir(dataset_id, base)
    if not target.exists() and not download:
        raise DatasetError(
            f"data set {dataset_id!r} is not in {base}; make it with `adpo-bench data make` "
            "or, for a Minari remote data set, pass --download"
        )
    manifest = read_manifest(dataset_id, base)
    if verify and manifest is not None:
        check_intact(dataset_id, manifest, base)
    with _minari_at(base) as minari:
        try:
            dataset = minari.load_dataset(dataset_id, download=download)
            episodes = list(dataset.iterate_episodes())
        except (OSError, KeyError, ValueError) as exc:
            raise DatasetError(f"data set {dataset_id!r} cannot be read ({type(exc).__name__}: {exc})") from exc
        except ImportError as exc:
            raise DatasetError(f"downloading {dataset_id!r} needs `pip install 'minari[hf]'` ({exc})") from exc
        except Exception as exc:  # network failures surface as library-specific exception types
            raise DatasetError(f"data set {dataset_id!r} could not be fetched: {type(exc).__name__}: {exc}") from exc
    if not episodes:
        raise DatasetError(f"data set {dataset_id!r} holds no episodes")
    return _flatten(episodes, {"manifest": manifest or {}, "dataset_id": dataset_id})


def fetch_dataset(dataset_id: str, *, root: str | Path | None = None) -> Path:
    """Download a data set from Minari's remote into the data root (needs ``minari[hf]`` and the network)."""
    base = data_root(root)
    target = dataset_dir(dataset_id, base)
    with _minari_at(base) as minari:
        try:
            minari.download_dataset(dataset_id)
        except ImportError as exc:
            raise DatasetError(f"downloading {dataset_id!r} needs `pip install 'adpo-bench[hub]'` ({exc})") from None
        except Exception as exc:  # offline, unknown id, or the hub's own error types
            reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
            raise DatasetError(
                f"data set {dataset_id!r} could not be fetched from Minari's remote ({reason}); it needs the "
                "network (HF_HUB_OFFLINE unset)"
            ) from None
    return target


def flat_observations(observations: Any) -> NDArray[np.float32]:
    """An episode's observations as one array: a Box's as they are; a goal-conditioned dict's as its
    ``observation`` entry followed by ``desired_goal`` when that is an array (Fetch's layout), its
    dict of fixed per-task goals left out (Franka Kitchen's)."""
    if not isinstance(observations, dict):
        return np.asarray(observations, dtype=np.float32)
    if "observation" not in observations:
        raise DatasetError(f"dict observations without an 'observation' entry (keys: {sorted(observations)})")
    parts = [np.asarray(observations["observation"], dtype=np.float32)]
    goal = observations.get("desired_goal")
    if goal is not None and not isinstance(goal, dict):
        parts.append(np.asarray(goal, dtype=np.float32))
    return np.concatenate(parts, axis=-1)


def _flatten(episodes: Sequence[Any], metadata: dict[str, Any]) -> Transitions:
    observations = [flat_observations(ep.observations) for ep in episodes]
    return Transitions(
        observations=np.concatenate([o[:-1] for o in observations]),
        next_observations=np.concatenate([o[1:] for o in observations]),
        actions=np.concatenate([np.asarray(ep.actions, dtype=np.float32) for ep in episodes]),
        rewards=np.concatenate([np.asarray(ep.rewards, dtype=np.float64) for ep in episodes]),
        terminations=np.concatenate([np.asarray(ep.terminations, dtype=bool) for ep in episodes]),
        truncations=np.concatenate([np.asarray(ep.truncations, dtype=bool) for ep in episodes]),
        episode_lengths=np.array([len(ep.actions) for ep in episodes], dtype=np.int64),
        metadata=metadata,
    )
