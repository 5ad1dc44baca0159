"""ADAPG against hand-computed steps, its Adam and RMSProp limits, and its optimizer contract."""

from __future__ import annotations

import io
import itertools
import math
import warnings

import pytest
import torch

from adpo_bench.optimizers import ADAPG, adapg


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


# --- the fused (torch.compile'd) step and the foreach step against a per-tensor reference ---------
SHAPES = [(7,), (3, 5), (2, 3, 4), (1,)]
PATHS = [pytest.param(False, id="foreach"), pytest.param(True, id="fused")]


def _reference(thetas, grads_per_step, lr, betas, lam, omega, eps, weight_decay, bias_correction):
    """Eq. 25 per tensor, as plainly as torch says it; a ``None`` gradient skips that tensor's step.
    ``lr`` is one value or one per step."""
    b1, b2 = betas
    lrs = lr if isinstance(lr, list) else [lr] * len(grads_per_step)
    thetas = [t.clone() for t in thetas]
    ms = [torch.zeros_like(t) for t in thetas]
    vs = [torch.zeros_like(t) for t in thetas]
    hs = [t.clone() for t in thetas]
    steps = [0] * len(thetas)
    for lr, grads in zip(lrs, grads_per_step, strict=True):
        for i, g in enumerate(grads):
            if g is None:
                continue
            steps[i] += 1
            ms[i] = b1 * ms[i] + (1 - b1) * g
            vs[i] = b2 * vs[i] + (1 - b2) * g * g
            m, v = ms[i], vs[i]
            if bias_correction:
                m, v = m / (1 - b1 ** steps[i]), v / (1 - b2 ** steps[i])
            h = thetas[i] * (1 - lr * weight_decay) - lr * ((1 - lam) * g + lam * m) / (v.sqrt() + eps)
            thetas[i] = omega * h + (1 - omega) * hs[i]
            hs[i] = h
    return thetas


def _gradients(n_steps, dtype, skip=((2, 3), (3, 1))):
    """Random gradients for SHAPES, ``None`` at the (step, tensor) pairs in ``skip``."""
    generator = torch.Generator().manual_seed(5)
    return [
        [None if (step, i) in skip else torch.randn(s, generator=generator, dtype=dtype) for i, s in enumerate(SHAPES)]
        for step in range(n_steps)
    ]


def _optimize(thetas, grads_per_step, groups=None, **kwargs):
    params = [torch.nn.Parameter(t.clone()) for t in thetas]
    opt = ADAPG([{"params": params[i : i + 1], **g} for i, g in enumerate(groups)] if groups else params, **kwargs)
    for grads in grads_per_step:
        for p, g in zip(params, grads, strict=True):
            p.grad = g
        opt.step()
    return [p.detach() for p in params]


@pytest.mark.parametrize("fused", PATHS)
@pytest.mark.parametrize(
    "omega, weight_decay, bias_correction", list(itertools.product([0.5, 1.0, 1.5], [0.0, 0.1], [False, True]))
)
def test_step_matches_per_tensor_reference(fused, omega, weight_decay, bias_correction):
    torch.manual_seed(4)
    thetas = [torch.randn(s, dtype=torch.float64) for s in SHAPES]
    grads = _gradients(5, torch.float64)
    hyper = dict(lr=0.01, betas=(0.8, 0.99), lam=0.7, omega=omega, eps=1e-8, weight_decay=weight_decay)
    ours = _optimize(thetas, grads, bias_correction=bias_correction, fused=fused, **hyper)
    expected = _reference(thetas, grads, bias_correction=bias_correction, **hyper)
    for a, b in zip(ours, expected, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("fused", PATHS)
def test_float32_step_matches_reference(fused):
    torch.manual_seed(4)
    thetas = [torch.randn(s) for s in SHAPES]
    grads = _gradients(5, torch.float32)
    hyper = dict(lr=0.01, betas=(0.9, 0.999), lam=0.9, omega=1.2, eps=1e-11, weight_decay=0.1)
    ours = _optimize(thetas, grads, bias_correction=True, fused=fused, **hyper)
    expected = _reference(
        [t.double() for t in thetas],
        [[None if g is None else g.double() for g in step] for step in grads],
        bias_correction=True,
        **hyper,
    )
    for a, b in zip(ours, expected, strict=True):
        torch.testing.assert_close(a, b.float(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("fused", PATHS)
def test_param_groups_keep_their_own_hyperparameters(fused):
    torch.manual_seed(6)
    thetas = [torch.randn(s, dtype=torch.float64) for s in SHAPES]
    grads = _gradients(4, torch.float64, skip=())
    groups = [
        dict(lr=0.01, omega=0.5),
        dict(lr=0.02, omega=1.5, weight_decay=0.1),
        dict(lr=0.005, lam=0.2, bias_correction=True),
        dict(betas=(0.5, 0.9)),
    ]
    defaults = dict(lr=0.03, betas=(0.9, 0.999), lam=0.9, omega=1.0, eps=1e-8, weight_decay=0.0, bias_correction=False)
    ours = _optimize(thetas, grads, groups=groups, fused=fused, **defaults)
    for i, group in enumerate(groups):
        expected = _reference(thetas[i : i + 1], [step[i : i + 1] for step in grads], **{**defaults, **group})
        torch.testing.assert_close(ours[i], expected[0], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("fused", PATHS)
def test_lr_from_a_scheduler_is_read_every_step(fused):
    torch.manual_seed(9)
    thetas = [torch.randn(s, dtype=torch.float64) for s in SHAPES]
    grads = _gradients(4, torch.float64, skip=())
    params = [torch.nn.Parameter(t.clone()) for t in thetas]
    opt = ADAPG(params, lr=0.1, omega=1.2, fused=fused)
    scheduler = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.5)
    for step in grads:
        for p, g in zip(params, step, strict=True):
            p.grad = g
        opt.step()
        scheduler.step()
    hyper = dict(betas=(0.9, 0.999), lam=0.9, omega=1.2, eps=1e-11, weight_decay=0.0, bias_correction=False)
    expected = _reference(thetas, grads, lr=[0.1, 0.05, 0.025, 0.0125], **hyper)
    for a, b in zip(params, expected, strict=True):
        torch.testing.assert_close(a.detach(), b, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("fused", PATHS)
def test_state_dict_round_trip_is_bit_identical_on_either_path(fused):
    torch.manual_seed(7)
    thetas = [torch.randn(s, dtype=torch.float64) for s in SHAPES]
    grads = _gradients(7, torch.float64)
    hyper = dict(lr=0.01, omega=1.3, weight_decay=0.05, bias_correction=True, fused=fused)
    params = [torch.nn.Parameter(t.clone()) for t in thetas]
    opt = ADAPG(params, **hyper)

    def run(ps, o, steps):
        for step in steps:
            for p, g in zip(ps, step, strict=True):
                p.grad = g
            o.step()

    run(params, opt, grads[:3])
    buffer = io.BytesIO()
    torch.save(opt.state_dict(), buffer)
    buffer.seek(0)
    twin = [torch.nn.Parameter(p.detach().clone()) for p in params]
    twin_opt = ADAPG(twin, lr=1.0, fused=fused)
    twin_opt.load_state_dict(torch.load(buffer, weights_only=True))
    assert set(twin_opt.state_dict()["state"][0]) == {"step", "exp_avg", "exp_avg_sq", "h_prev"}
    run(params, opt, grads[3:])
    run(twin, twin_opt, grads[3:])
    for a, b in zip(params, twin, strict=True):
        assert torch.equal(a, b)


def test_a_foreach_state_dict_continues_on_the_fused_step():
    torch.manual_seed(8)
    thetas = [torch.randn(s, dtype=torch.float64) for s in SHAPES]
    grads = _gradients(6, torch.float64, skip=())
    results = []
    for second in (False, True):
        params = [torch.nn.Parameter(t.clone()) for t in thetas]
        opt = ADAPG(params, lr=0.01, omega=0.7, fused=False)
        for i, step in enumerate(grads):
            if i == 3:
                state = opt.state_dict()
                opt = ADAPG(params, fused=second)
                opt.load_state_dict(state)
            for p, g in zip(params, step, strict=True):
                p.grad = g
            opt.step()
        results.append(params)
    for a, b in zip(*results, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_auto_fuses_only_large_buckets_and_the_default_never_compiles(monkeypatch):
    calls = []

    def record(*args):
        calls.append(sum(p.numel() for p in args[0]))
        adapg._fused_update(*args)

    monkeypatch.setattr(adapg, "_compiled_update", lambda layout: record)
    small = torch.nn.Parameter(torch.zeros(adapg.FUSED_MIN_NUMEL - 1))
    large = torch.nn.Parameter(torch.zeros(adapg.FUSED_MIN_NUMEL))
    for p in (small, large):
        p.grad = torch.ones_like(p)
        ADAPG([p], fused=None).step()
        ADAPG([p]).step()
    assert calls == [adapg.FUSED_MIN_NUMEL]


def test_falls_back_to_foreach_when_torch_compile_fails(monkeypatch):
    def broken(*args):
        raise torch._dynamo.exc.BackendCompilerFailed(broken, RuntimeError("no compiler"), None)

    monkeypatch.setattr(adapg, "_compiled_update", lambda layout: broken)
    monkeypatch.setattr(adapg, "_compile_failed", False)
    p, q = (torch.nn.Parameter(torch.ones(adapg.FUSED_MIN_NUMEL)) for _ in range(2))
    p.grad, q.grad = torch.ones_like(p), torch.ones_like(q)
    with pytest.warns(RuntimeWarning, match="no compiler"):
        ADAPG([p], lr=0.1, fused=None).step()
    ADAPG([q], lr=0.1, fused=False).step()
    assert torch.equal(p, q)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ADAPG([p], lr=0.1, fused=None).step()  # once failed, foreach without asking again
    with pytest.raises(torch._dynamo.exc.BackendCompilerFailed):
        ADAPG([p], lr=0.1, fused=True).step()
