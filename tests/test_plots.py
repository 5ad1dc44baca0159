"""The learning-curve figure: one panel per algorithm, and the raw return beside a normalised one."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

from adpo_bench import registry
from adpo_bench.report.collect import collect
from adpo_bench.report.plots import plot_task, return_scale
from adpo_bench.store.layout import ResultStore

COMMITTED = ResultStore(Path(__file__).parent.parent / "leaderboards" / "results")


def _png_size(path: Path) -> tuple[int, int]:
    width, height = struct.unpack(">II", path.read_bytes()[16:24])
    return width, height


def test_the_raw_return_axis_is_the_tasks_own_normalisation():
    hopper = registry.tasks.get("hopper")
    slope, intercept = return_scale(collect(COMMITTED, "demo"), "hopper")
    assert abs(intercept - hopper.score_min) < 1e-6 and abs(slope - (hopper.score_max - hopper.score_min)) < 1e-6


def test_no_raw_axis_where_the_metric_is_not_a_normalised_return():
    results = collect(COMMITTED, "smoke")
    assert return_scale(results, "reach") is not None
    assert return_scale(dataclasses.replace(results, metrics={"reach": "success_rate"}), "reach") is None


def test_one_panel_per_algorithm_three_to_a_row_and_the_same_bytes_twice(tmp_path: Path):
    results = collect(COMMITTED, "demo")
    plot_task(results, "hopper", tmp_path / "a.png")
    plot_task(results, "hopper", tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    width, height = _png_size(tmp_path / "a.png")
    one = dataclasses.replace(results, algorithms=["dppo"], cells=results.select(algorithm="dppo"))
    plot_task(one, "hopper", tmp_path / "one.png")
    one_width, one_height = _png_size(tmp_path / "one.png")
    assert width == 3 * 420 and one_width == 640  # six panels three to a row; one panel keeps the old width
    assert height - one_height == 300  # a second row of panels
