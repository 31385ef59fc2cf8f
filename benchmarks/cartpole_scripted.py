"""What SIPO-RBF's paper form scores on CartPole, per aggregate, for scripted ways to meet the constraint.

``own_envs.py --task cartpole-hold`` found SIPO-RBF's policy 2 dropping the pole: under ``delta: auto``'s
paper form summed over the episode (``diversity_aggregate: sum``) every step near the archive costs, so a
shorter episode costs less. This scores scripted episodes against archive 1 of a finished population,
with that population's recorded feature scale and SIPO's defaults (``state_stack`` 4, ``rbf_variance_per_dim``
0.02): a linear balancing controller ``push right iff (x - target) + 1.5 xdot + 18 theta + 3 thetadot > 0``
that holds the cart at a target, and the same controller giving up (always pushing left) after a number
of steps. It prints each episode's length, where it held the cart, and its ``D_1`` under both aggregates,
with the population's ``delta`` (chosen for the sum)::

    python benchmarks/cartpole_scripted.py --run-dir runs/own_cart/cartpole-hold/rbf/default/seed0
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rllib_sipo.archives.format import read_archive  # noqa: E402
from rllib_sipo.diversity.features import minmax_normalize, stack_recent  # noqa: E402
from rllib_sipo.diversity.rbf import rbf_intrinsic_reward, rbf_sigma2  # noqa: E402
from rllib_sipo.population.progress import markdown_table  # noqa: E402

STATE_STACK = 4
RBF_GAMMA = 0.02
#: (name, cart target in m, step from which the controller gives up; None: never)
SCRIPTS = [
    ("hold the centre", 0.0, None),
    ("hold left (-1.2 m)", -1.2, None),
    ("hold right (+1.2 m)", 1.2, None),
    ("centre, give up at step 100", 0.0, 100),
    ("centre, give up at step 250", 0.0, 250),
]


def scripted_positions(target: float, give_up_at, seed: int) -> np.ndarray:
    """Cart positions ``(T + 1, 1)`` of one CartPole-v1 episode under the scripted controller."""
    env = gym.make("CartPole-v1")
    observation, _ = env.reset(seed=seed)
    positions, step = [observation[0]], 0
    while True:
        x, x_dot, theta, theta_dot = observation
        push = (x - target) + 1.5 * x_dot + 18.0 * theta + 3.0 * theta_dot > 0
        action = 0 if give_up_at is not None and step >= give_up_at else int(push)
        observation, _, terminated, truncated, _ = env.step(action)
        positions.append(observation[0])
        step += 1
        if terminated or truncated:
            return np.asarray(positions, np.float32)[:, None]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run-dir", required=True, help="a finished cartpole-hold population (SIPO-RBF, auto)")
    parser.add_argument("--resets", type=int, default=2, help="episodes per script (reset seeds 0..n-1)")
    args = parser.parse_args(argv)
    with open(os.path.join(args.run_dir, "population.json")) as handle:
        manifest = json.load(handle)
    scale = manifest["feature_scale"]
    low, high = (np.asarray(scale[k], np.float32) for k in ("low", "high"))
    archive = minmax_normalize(
        read_archive(os.path.join(args.run_dir, "archives", "archive_1.parquet")).features, low, high
    )
    sigma2 = rbf_sigma2(archive.shape[1], gamma=RBF_GAMMA)
    rows = []
    for name, target, give_up_at in SCRIPTS:
        for seed in range(args.resets):
            positions = scripted_positions(target, give_up_at, seed)
            states = minmax_normalize(stack_recent(positions, STATE_STACK)[1:], low, high)
            rewards = rbf_intrinsic_reward(
                torch.from_numpy(states).double(), torch.from_numpy(archive).double(), sigma2=sigma2, form="paper"
            ).numpy()
            held = float(np.median(positions[len(positions) // 2 :, 0]))
            rows.append([name, seed, len(rewards), f"{held:.2f}", f"{rewards.sum():.1f}", f"{rewards.mean():.3f}"])
    calibration = manifest.get("calibration") or {}
    print(
        f"archive 1 of {args.run_dir}: delta {calibration.get('delta')} (sum), same-strategy level {calibration.get('level')}"
    )
    print(markdown_table(["script", "reset", "steps", "cart held at (m)", "D_1, sum", "D_1, mean"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
