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


def _mujoco_medium(task: str) -> Callable[..., dict[str, Any]]:
    def make(*args: Any, **kwargs: Any) -> dict[str, Any]:
        from adpo_bench.datasets.mujoco_medium import make_medium

        return make_medium(task, *args, **kwargs)

    return make


def _manipulation(task: str) -> Callable[..., dict[str, Any]]:
    def make(*args: Any, **kwargs: Any) -> dict[str, Any]:
        from adpo_bench.datasets.manipulation_demos import make_demonstrations

        return make_demonstrations(task, *args, **kwargs)

    return make


def _fetch(task: str) -> Callable[..., dict[str, Any]]:
    def make(*args: Any, **kwargs: Any) -> dict[str, Any]:
        from adpo_bench.datasets.fetch_demos import make_expert_demonstrations

        return make_expert_demonstrations(task, *args, **kwargs)

    return make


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
        _mujoco_medium("hopper"),
        "1M transitions of an SB3 SAC policy stopped at return 1200 on Hopper-v5 (needs [behaviour]; ~1 h)",
    ),
    "walker2d-medium": DatasetMaker(
        "walker2d-medium",
        "adpo_bench/walker2d/medium-v0",
        "walker2d",
        _mujoco_medium("walker2d"),
        "1M transitions of an SB3 SAC policy stopped at return 3400 on Walker2d-v5 (needs [behaviour]; ~2 h)",
    ),
    "halfcheetah-medium": DatasetMaker(
        "halfcheetah-medium",
        "adpo_bench/halfcheetah/medium-v0",
        "halfcheetah",
        _mujoco_medium("halfcheetah"),
        "1M transitions of an SB3 SAC policy stopped at return 5000 on HalfCheetah-v5 (needs [behaviour]; ~1.5 h)",
    ),
    **{
        f"{task}-mh": DatasetMaker(
            f"{task}-mh",
            f"robomimic/{task}/mh",
            task,
            _manipulation(task),
            f"200 demonstrations of the scripted {task} expert in robomimic's layout (needs [manipulation]; {minutes})",
        )
        for task, minutes in (("lift", "~5 min"), ("can", "~8 min"), ("square", "~10 min"))
    },
    **{
        f"{task}-expert": DatasetMaker(
            f"{task}-expert",
            f"adpo_bench/{task}/expert-v0",
            task,
            _fetch(task),
            f"400 successful episodes of the scripted {task} expert, Minari format (needs [robotics]; ~1 min)",
        )
        for task in ("fetch-push", "fetch-pick-and-place")
    },
}

__all__ = ["MAKERS", "DatasetError", "DatasetMaker", "Episode", "Transitions", "load_transitions", "write_dataset"]
