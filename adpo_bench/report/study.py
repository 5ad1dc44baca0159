"""The ADPO study's own tables (Jiang & Yang), for side-by-side comparison.

Table 1 marks ADAPG against each baseline per task: "Y" above, "--" on par (read from learning
curves; no test is described). Table 2 gives the ω used per method and task.
"""

from __future__ import annotations

TASKS = ("hopper", "halfcheetah", "walker2d", "can", "lift", "square")
ALGORITHMS = ("dppo", "dipo", "idql", "dql", "qsm", "dawr")

_TABLE1 = {
    "hopper": ("Y", "Y", "Y", "Y", "--", "Y"),
    "halfcheetah": ("Y", "Y", "--", "Y", "--", "--"),
    "walker2d": ("Y", "Y", "--", "Y", "Y", "--"),
    "can": ("Y", "Y", "--", "--", "Y", "--"),
    "lift": ("--", "--", "Y", "--", "Y", "Y"),
    "square": ("Y", "Y", "Y", "--", "--", "Y"),
}
_TABLE2 = {
    "hopper": (1.2, 1.5, 0.8, 1.0, 1.2, 1.2),
    "halfcheetah": (0.8, 1.2, 0.8, 0.6, 0.8, 1.2),
    "walker2d": (1.5, 1.5, 1.2, 1.0, 1.0, 1.5),
    "can": (1.5, 1.0, 1.0, 1.0, 1.0, 1.0),
    "lift": (1.5, 1.5, 1.5, 1.5, 1.2, 1.5),
    "square": (1.5, 1.5, 1.5, 1.5, 1.5, 1.2),
}

TABLE1: dict[tuple[str, str], str] = {
    (task, algo): mark for task, row in _TABLE1.items() for algo, mark in zip(ALGORITHMS, row, strict=True)
}
TABLE2_OMEGA: dict[tuple[str, str], float] = {
    (task, algo): omega for task, row in _TABLE2.items() for algo, omega in zip(ALGORITHMS, row, strict=True)
}
STUDY_LABEL = {"Y": "above", "--": "on par"}

BEYOND_MARK = "†"
BEYOND_NOTE = "beyond the study's six tasks (the study has no result to compare with)."


def beyond_study(tasks: list[str] | tuple[str, ...]) -> bool:
    return any(task not in TASKS for task in tasks)


def task_label(task: str) -> str:
    """A task's name in the verdict tables, marked when the study did not run it."""
    return task if task in TASKS else f"{task}{BEYOND_MARK}"
