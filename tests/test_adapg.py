"""ADAPG against hand-computed steps, its Adam and RMSProp limits, and its optimizer contract."""

from __future__ import annotations

import io
import math

import pytest
import torch

from adpo_bench.optimizers import ADAPG


def _adapg_reference(theta0, grads, lr, b1, b2, lam, omega, eps):
    """The update of the study's Eq. 25 in plain Python floats, one coordinate."""
    theta, m, v, h_prev = theta0, 0.0, 0.0, theta0
    out = []
    for g in grads:
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        h = theta - lr * ((1 - lam) * g + lam * m) / (math.sqrt(v) + eps)
        theta = omega * h + (1 - omega) * h_prev
        h_prev = h
        out.append(theta)
    return out


def _run(opt_cls, values, grads, **kwargs):
    p = torch.nn.Parameter(torch.tensor(values, dtype=torch.float64))
    opt = opt_cls([p], **kwargs)
    history = []
    for g in grads:
        p.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
        history.append(p.detach().clone())
    return history


def test_matches_hand_computed_sequence_with_extrapolation():
    grads = [[0.5, -2.0], [0.1, 1.0], [-0.3, 0.25], [2.0, 0.0]]
    kwargs = dict(lr=0.01, betas=(0.9, 0.999), lam=0.7, omega=1.3, eps=1e-11)
    history = _run(ADAPG, [1.0, -1.0], grads, **kwargs)
    for coord, theta0 in enumerate([1.0, -1.0]):
        expected = _adapg_reference(theta0, [g[coord] for g in grads], 0.01, 0.9, 0.999, 0.7, 1.3, 1e-11)
        assert [h[coord].item() for h in history] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_first_step_has_no_bias_correction():
    # m1 = 0.1 g, v1 = 0.001 g²: the step is lr·(0.1·lam_part…) ≈ 3.16·lr at lam = 1, 31.6·lr at lam = 0.
    for lam, factor in ((1.0, 0.1 / math.sqrt(0.001)), (0.0, 1 / math.sqrt(0.001))):
        (theta,) = _run(ADAPG, [0.0], [[1.0]], lr=1e-3, lam=lam)
        assert theta.item() == pytest.approx(-1e-3 * factor, rel=1e-9)


def test_adam_limit_with_bias_correction():
    torch.manual_seed(0)
    grads = torch.randn(6, 5, dtype=torch.float64).tolist()
    ours = _run(ADAPG, [0.3] * 5, grads, lr=0.02, lam=1.0, omega=1.0, eps=1e-8, bias_correction=True)
    adam = _run(torch.optim.Adam, [0.3] * 5, grads, lr=0.02, eps=1e-8)
    for a, b in zip(ours, adam, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_rmsprop_limit():
    torch.manual_seed(1)
    grads = torch.randn(6, 4, dtype=torch.float64).tolist()
    ours = _run(ADAPG, [0.5] * 4, grads, lr=0.01, betas=(0.9, 0.99), lam=0.0, omega=1.0, eps=1e-8)
    rms = _run(torch.optim.RMSprop, [0.5] * 4, grads, lr=0.01, alpha=0.99, eps=1e-8)
    for a, b in zip(ours, rms, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_decoupled_weight_decay():
    (with_wd,) = _run(ADAPG, [2.0], [[1.0]], lr=0.1, lam=1.0, weight_decay=0.5)
    (without,) = _run(ADAPG, [2.0], [[1.0]], lr=0.1, lam=1.0)
    assert with_wd.item() == pytest.approx(without.item() - 0.1 * 0.5 * 2.0, rel=1e-12)


def test_reads_lr_from_param_group_every_step():
    p = torch.nn.Parameter(torch.zeros(1, dtype=torch.float64))
    opt = ADAPG([p], lr=0.1, lam=0.0)
    scheduler = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.5)
    lrs, grads = [], [1.0, -0.5, 2.0]
    for g in grads:
        lrs.append(opt.param_groups[0]["lr"])
        p.grad = torch.tensor([g], dtype=torch.float64)
        opt.step()
        scheduler.step()
    theta, v = 0.0, 0.0
    for lr, g in zip(lrs, grads, strict=True):
        v = 0.999 * v + 0.001 * g * g
        theta -= lr * g / (math.sqrt(v) + 1e-11)
    assert lrs == [0.1, 0.05, 0.025]
    assert p.item() == pytest.approx(theta, rel=1e-12)


def test_state_dict_round_trip_continues_identically():
    torch.manual_seed(3)
    model = torch.nn.Linear(4, 3).double()
    twin = torch.nn.Linear(4, 3).double()
    twin.load_state_dict(model.state_dict())
    opt = ADAPG(model.parameters(), lr=1e-2, omega=1.4, lam=0.8)
    x = torch.randn(16, 4, dtype=torch.float64)

    def step(m, o):
        o.zero_grad()
        (m(x) ** 2).sum().backward()
        o.step()

    for _ in range(3):
        step(model, opt)
    twin.load_state_dict(model.state_dict())
    twin_opt = ADAPG(twin.parameters(), lr=123.0)
    buffer = io.BytesIO()
    torch.save(opt.state_dict(), buffer)
    buffer.seek(0)
    twin_opt.load_state_dict(torch.load(buffer, weights_only=True))
    assert twin_opt.param_groups[0]["omega"] == 1.4
    for _ in range(4):
        step(model, opt)
        step(twin, twin_opt)
    for a, b in zip(model.parameters(), twin.parameters(), strict=True):
        assert torch.equal(a, b)


def test_parameters_without_gradient_are_untouched():
    a = torch.nn.Parameter(torch.ones(2))
    b = torch.nn.Parameter(torch.ones(2))
    opt = ADAPG([a, b], lr=0.1)
    a.grad = torch.ones(2)
    opt.step()
    assert torch.equal(b, torch.ones(2)) and b not in opt.state
    assert not torch.equal(a, torch.ones(2))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(omega=0.0), "omega"),
        (dict(omega=1.6), "omega"),
        (dict(lam=1.5), "lam"),
        (dict(lr=-1.0), "lr"),
        (dict(eps=0.0), "eps"),
        (dict(betas=(1.0, 0.9)), "betas"),
    ],
)
def test_invalid_hyperparameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ADAPG([torch.nn.Parameter(torch.zeros(1))], **kwargs)
