"""The replay buffer: circular order, a checkpoint round trip that samples identically after wrapping, writes."""

from __future__ import annotations

import io

import torch

from adpo_bench.algorithms.base import Transition
from adpo_bench.algorithms.replay import ReplayBuffer


def _step(i: int, n_envs: int = 2) -> Transition:
    value = torch.full((n_envs, 3), float(i))
    return Transition(
        obs=value,
        actions=torch.full((n_envs, 4, 2), float(i)),
        reward=torch.full((n_envs,), float(i)),
        terminated=torch.zeros(n_envs, dtype=torch.bool),
        truncated=torch.zeros(n_envs, dtype=torch.bool),
        next_obs=value + 1,
    )


def _round_trip(buffer: ReplayBuffer) -> tuple[ReplayBuffer, int]:
    """A fresh buffer of the same shape loaded from ``buffer``'s checkpoint, and that checkpoint's size in bytes."""
    saved = io.BytesIO()
    torch.save(buffer.state_dict(), saved)
    saved.seek(0)
    restored = ReplayBuffer(buffer.capacity, buffer.n_envs, 3, (4, 2))
    restored.load_state_dict(torch.load(saved, weights_only=True))
    return restored, len(saved.getvalue())


def test_wraps_and_keeps_time_order():
    buffer = ReplayBuffer(3, 2, 3, (4, 2), reward_scale=0.5)
    for i in range(5):
        buffer.add(_step(i))
    assert len(buffer) == 6
    ordered = buffer.ordered()
    assert ordered["obs"][:, 0, 0].tolist() == [2.0, 3.0, 4.0]
    assert ordered["reward"][:, 0].tolist() == [1.0, 1.5, 2.0]


def test_checkpoint_round_trip_after_wrapping_samples_identically():
    buffer = ReplayBuffer(4, 2, 3, (4, 2))
    for i in range(6):
        buffer.add(_step(i))
    restored, _ = _round_trip(buffer)
    for b in (buffer, restored):
        b.add(_step(6))
    torch.manual_seed(0)
    a = buffer.sample(32)
    torch.manual_seed(0)
    b = restored.sample(32)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(buffer.ordered()["obs"], restored.ordered()["obs"])


def test_write_overwrites_only_the_given_transitions():
    buffer = ReplayBuffer(3, 2, 3, (4, 2))
    for i in range(3):
        buffer.add(_step(i))
    steps, envs = torch.tensor([0, 2]), torch.tensor([1, 0])
    buffer.write("actions", steps, envs, torch.full((2, 4, 2), -5.0))
    written = torch.zeros(3, 2, dtype=torch.bool)
    written[steps, envs] = True
    actions = buffer.data["actions"]
    assert (actions[written] == -5.0).all()
    assert torch.equal(actions[~written][:, 0, 0], torch.tensor([0.0, 1.0, 1.0, 2.0]))  # the rest as added
    assert torch.equal(buffer.gather(steps, envs)["obs"], torch.tensor([[0.0] * 3, [2.0] * 3]))  # obs untouched


def test_a_checkpoint_of_a_filling_buffer_holds_its_filled_rows_not_its_capacity():
    """torch.save writes a slice's whole storage: a 10,000-step buffer with 10 steps in it must not save 10,000."""
    buffer = ReplayBuffer(10_000, 2, 3, (4, 2))
    for i in range(10):
        buffer.add(_step(i))
    restored, saved_bytes = _round_trip(buffer)
    full_rows = sum(v.numel() * v.element_size() for v in buffer.data.values())
    assert saved_bytes < full_rows / 100
    for key in buffer.data:
        assert torch.equal(buffer.data[key], restored.data[key]), key
