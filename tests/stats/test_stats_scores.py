import numpy as np
import pytest

from adpo_bench.stats import auc_score, final_score


def test_final_score_averages_last_tenth() -> None:
    assert final_score(np.arange(1.0, 101.0)) == pytest.approx(95.5)


def test_final_score_point_count_is_not_inflated_by_float_error() -> None:
    curve = [0.0] * 26 + [100.0, 1.0, 2.0, 3.0]
    assert final_score(curve, fraction=0.1) == pytest.approx(2.0)


def test_final_score_respects_minimum_and_caps_at_length() -> None:
    curve = [1.0, 2.0, 3.0, 4.0, 5.0]
    assert final_score(curve) == 5.0
    assert final_score(curve, minimum=3) == pytest.approx(4.0)
    assert final_score(curve, minimum=50) == pytest.approx(3.0)
    assert final_score(curve, fraction=1.0) == pytest.approx(3.0)


@pytest.mark.parametrize(("values", "fraction", "minimum"), [([], 0.1, 1), ([1.0], 0.0, 1), ([1.0], 0.1, 0)])
def test_final_score_rejects_bad_input(values: list[float], fraction: float, minimum: int) -> None:
    with pytest.raises(ValueError):
        final_score(values, fraction=fraction, minimum=minimum)


def test_auc_score_is_mean_height_on_uneven_grid() -> None:
    assert auc_score([0.0, 1.0, 3.0], [0.0, 1.0, 3.0]) == pytest.approx(4.5 / 3.0)
    assert auc_score([10.0, 20.0, 50.0], [2.0, 2.0, 2.0]) == pytest.approx(2.0)


def test_auc_score_single_point_is_its_value() -> None:
    assert auc_score([7.0], [0.25]) == 0.25


@pytest.mark.parametrize(
    ("x", "y"), [([], []), ([0.0, 1.0], [1.0]), ([0.0, 0.0], [1.0, 2.0]), ([1.0, 0.0], [1.0, 2.0])]
)
def test_auc_score_rejects_bad_input(x: list[float], y: list[float]) -> None:
    with pytest.raises(ValueError):
        auc_score(x, y)
