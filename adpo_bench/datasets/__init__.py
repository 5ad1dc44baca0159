"""Demonstration data sets: the makers behind ``adpo-bench data make NAME`` and the Minari loader."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from adpo_bench.datasets.minari_io import DatasetError, Episode, Transitions, load_transitions, write_dataset


@dataclass(frozen=True)
class DatasetMaker:
    """How the project makes one data set offline: ``make(root, progress=...) -> manifest``."""

    name: str
    dataset_id: str
    task: str
    make: Callable[..., dict[str, Any]]
    description: str


def _reach_medium(*args: Any, **kwargs: Any) -> dict[str, Any]:
    from adpo_bench.datasets.reach_demos import make_reach_medium

    return make_reach_medium(*args, **kwargs)


def _hopper_medium(*args: Any, **kwargs: Any) -> dict[str, Any]:
    from adpo_bench.datasets.mujoco_medium import make_hopper_medium

    return make_hopper_medium(*args, **kwargs)


def _walker2d_medium(*args: Any, **kwargs: Any) -> dict[str, Any]:
    from adpo_bench.datasets.mujoco_medium import make_walker2d_medium

    return make_walker2d_medium(*args, **kwargs)


def _halfcheetah_medium(*args: Any, **kwargs: Any) -> dict[str, Any]:
    from adpo_bench.datasets.mujoco_medium import make_halfcheetah_medium

    return make_halfcheetah_medium(*args, **kwargs)


MAKERS: dict[str, DatasetMaker] = {
    "reach-medium": DatasetMaker(
        "reach-medium",
        "adpo_bench/reach/medium-v0",
        "reach",
        _reach_medium,
        "scripted medium demonstrator for the reach task (seconds)",
    ),
    "hopper-medium": DatasetMaker(
        "hopper-medium",
        "adpo_bench/hopper/medium-v0",
        "hopper",
        _hopper_medium,
        "1M transitions of an SB3 SAC policy stopped at return 1200 on Hopper-v5 (needs [behaviour]; ~50 min)",
    ),
    "walker2d-medium": DatasetMaker(
        "walker2d-medium",
        "adpo_bench/walker2d/medium-v0",
        "walker2d",
        _walker2d_medium,
        "1M transitions of an SB3 SAC policy stopped at return 1700 on Walker2d-v5 (needs [behaviour]; ~50 min)",
    ),
    "halfcheetah-medium": DatasetMaker(
        "halfcheetah-medium",
        "adpo_bench/halfcheetah/medium-v0",
        "halfcheetah",
        _halfcheetah_medium,
        "1M transitions of an SB3 SAC policy stopped at return 4000 on HalfCheetah-v5 (needs [behaviour]; ~50 min)",
    ),
}

__all__ = ["MAKERS", "DatasetError", "DatasetMaker", "Episode", "Transitions", "load_transitions", "write_dataset"]
