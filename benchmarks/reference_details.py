"""How much three small numerical details of the reference change (issue 26, item 5), measured.

* the chain's initial noise, clamped to ±3 by default and not by the reference (``reference_initial_noise``):
  the share of action chunks whose x_K the clamp touches, and how far it moves their actions, on the
  shipped Hopper policy at the states of a short rollout;
* the action range's +1e-6 when un-normalising (the reference has none): the largest raw-action shift;
* the running reward scaler's variance (``reference_reward_scaler``): the relative difference of its
  scale 1/std after each of ``--iterations`` DPPO iterations of Hopper-sized reward blocks.

    python benchmarks/reference_details.py [--iterations 100]

prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np
import torch

from adpo_bench import registry
from adpo_bench.algorithms.common import RunningRewardScaler
from adpo_bench.checkpoints.io import load_checkpoint
from adpo_bench.policy.diffusion import DiffusionPolicy

RANDN_CLIP = 3.0
ROLLOUT_ENVS, ROLLOUT_CHUNKS = 40, 60
SCALER_ENVS, SCALER_STEPS, EPISODE_CHUNKS = 40, 500, 250


def hopper_states(policy: DiffusionPolicy, normalization: Any) -> torch.Tensor:
    """The normalised observations the pre-trained Hopper policy visits in a short rollout."""
    env = registry.tasks.get("hopper").make_env(ROLLOUT_ENVS, 0, normalization)
    obs, _ = env.reset()
    seen = []
    torch.manual_seed(0)
    for _ in range(ROLLOUT_CHUNKS):
        seen.append(torch.from_numpy(obs))
        actions, _ = policy.sample(torch.from_numpy(obs), min_std=0.1)
        obs = env.step(actions.numpy())[0]
    env.close()
    return torch.cat(seen)


def initial_noise(policy: DiffusionPolicy, states: torch.Tensor) -> dict[str, float]:
    sampled = {}
    for clip_initial in (True, False):
        torch.manual_seed(1)
        actions, chain = policy.sample(
            states, randn_clip=RANDN_CLIP, clip_initial=clip_initial, record_last=policy.denoising_steps
        )
        assert chain is not None
        sampled[clip_initial] = actions, chain[:, 0]
    touched = (sampled[False][1].abs() > RANDN_CLIP).flatten(1).any(dim=1)
    moved = (sampled[True][0] - sampled[False][0]).abs().flatten(1).amax(dim=1)
    return {
        "chunks": int(touched.numel()),
        "touched_share": float(touched.float().mean()),
        "touched_share_expected": 1 - (1 - math.erfc(RANDN_CLIP / math.sqrt(2))) ** sampled[True][0][0].numel(),
        "largest_action_change_touched": float(moved[touched].max()),
        "mean_action_change_touched": float(moved[touched].mean()),
        "largest_action_change_untouched": float(moved[~touched].max()),
    }


def action_range(normalization: Any) -> dict[str, float]:
    chunk = np.linspace(-1.0, 1.0, 201)[:, None]
    project = normalization.unnormalize_action(chunk)
    reference = (chunk + 1) / 2 * (normalization.act_max - normalization.act_min) + normalization.act_min
    width = normalization.act_max - normalization.act_min
    return {
        "largest_raw_shift": float(np.abs(project - reference).max()),
        "largest_shift_over_range": float((np.abs(project - reference) / width).max()),
    }


def reward_scaler(iterations: int) -> dict[str, float]:
    generator = torch.Generator().manual_seed(2)
    scalers = {flag: RunningRewardScaler(SCALER_ENVS, reference=flag) for flag in (False, True)}
    dones = torch.zeros(SCALER_STEPS, SCALER_ENVS, dtype=torch.bool)
    dones[EPISODE_CHUNKS - 1 :: EPISODE_CHUNKS] = True
    differences = []
    for _ in range(iterations):
        rewards = 12.0 + 2.0 * torch.randn(SCALER_STEPS, SCALER_ENVS, generator=generator, dtype=torch.float64)
        for scaler in scalers.values():
            scaler(rewards, dones)
        scale = {flag: 1 / math.sqrt(float(s.var) + s.eps) for flag, s in scalers.items()}
        differences.append(abs(scale[True] / scale[False] - 1))
    return {"first_iteration": differences[0], "largest": max(differences), "last": differences[-1]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=100)
    args = parser.parse_args()
    task = registry.tasks.get("hopper")
    assert task.default_checkpoint is not None
    policy, normalization = load_checkpoint(registry.checkpoints.get(task.default_checkpoint), task)
    with torch.no_grad():
        noise = initial_noise(policy, hopper_states(policy, normalization))
    out = {
        "initial_noise_hopper": noise,
        "action_range_hopper": action_range(normalization),
        "reward_scaler": reward_scaler(args.iterations),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
