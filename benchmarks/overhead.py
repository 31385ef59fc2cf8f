"""SIPO's cost on top of PPO, measured side by side (issue "Performance", item 2).

Trains the same env (Navigation2D, 4 landmarks), batch, model and seed with plain PPO and with SIPO
against K = 0, 1, 3, 7 archives (RBF and WD), alternating one training iteration of each variant per
round so that machine load affects all variants alike, and prints the median wall time per
iteration and its ratio to PPO's. Archives hold ``--archive-states`` states each (16k by default),
drawn uniformly over the arena and written with the package's own archive writer, so every variant
pays for the full archive size (``archive_max_states`` is lifted).

    python benchmarks/overhead.py                      # full table (a few minutes on 2 cores)
    python benchmarks/overhead.py --quick              # K in {0, 3}, 3 rounds
    python benchmarks/overhead.py --markdown out.md --csv out.csv
    python benchmarks/overhead.py --hidden 64 64 --num-envs 32   # the tuned navigation examples' model
    python benchmarks/overhead.py --hidden 64 64 --num-envs 32 --ks 0 3 --measures rbf \
        --rbf-estimators exact coreset --normalize-actions true false   # issue 14's target, item 4

``--rbf-estimators coreset`` adds SIPO-RBF variants whose reward uses a ``rbf_coreset_size``-cell coreset of
each archive (``rbf_estimator="coreset"``, :mod:`rllib_sipo.diversity.coreset`); ``--normalize-actions
false`` runs every variant with RLlib's ``normalize_actions=False`` (the env clips its actions itself, so
the env sees the same velocities, up to the rounding of RLlib's unsquash).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import ray
from ray.rllib.algorithms.ppo import PPOConfig

import rllib_sipo  # noqa: F401  (registers the environments)
from rllib_sipo import SIPOConfig
from rllib_sipo.archives.format import ArchiveMetadata, write_archive
from rllib_sipo.diversity.features import FeatureSpec
from rllib_sipo.population.progress import markdown_table

FEATURES = [0, 1]  # the agent's position
STATE_STACK = 4  # paper Sec. 5.2
NO_NORMALIZE_SUFFIX = ", normalize_actions=False"


def write_uniform_archive(path: str, num_states: int, seed: int) -> str:
    """An archive of ``num_states`` stacked agent positions spread over the arena."""
    rng = np.random.default_rng(seed)
    episode_len = 100
    n = (num_states // episode_len) * episode_len
    positions = rng.uniform(-1, 1, size=(n, STATE_STACK * len(FEATURES))).astype(np.float32)
    ids = np.repeat(np.arange(n // episode_len), episode_len)
    timesteps = np.tile(np.arange(1, episode_len + 1), n // episode_len)
    metadata = ArchiveMetadata(
        feature_spec=FeatureSpec(FEATURES).to_dict(),
        feature_dim=len(FEATURES),
        state_stack=STATE_STACK,
        env_id="Navigation2D",
        policy_index=1,
        seed=seed,
    )
    write_archive(
        path,
        features=positions,
        episode_ids=ids,
        timesteps=timesteps,
        rewards=np.zeros(n),
        episode_returns=np.zeros(n),
        is_last=timesteps == episode_len,
        terminated=np.zeros(n, bool),
        metadata=metadata,
    )
    return path


def common(config, args, normalize_actions: bool = True):
    return (
        config.environment("Navigation2D", env_config={"num_landmarks": 4}, normalize_actions=normalize_actions)
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.num_envs)
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=args.minibatch,
            num_epochs=args.epochs,
            gamma=0.997,
            lr=3e-4,
            entropy_coeff=0.0,
        )
        .rl_module(model_config={"fcnet_hiddens": list(args.hidden)})
        .debugging(seed=0)
    )


def variants(args, archive_paths):
    """(name, config) of every variant: PPO, then SIPO per measure, K and RBF estimator, for each
    ``normalize_actions`` value (suffix ``, normalize_actions=False``)."""
    for normalize in args.normalize_actions:
        suffix = "" if normalize else NO_NORMALIZE_SUFFIX
        yield "PPO" + suffix, common(PPOConfig(), args, normalize)
        for measure in args.measures:
            estimators = [
                (est, size)
                for est in args.rbf_estimators
                for size in (args.coreset_sizes if est == "coreset" else [None])
            ]
            for k in args.ks:
                for estimator, size in estimators if measure == "rbf" else [("exact", None)]:
                    if k == 0 and (measure != args.measures[0] or (estimator, size) != estimators[0]):
                        continue  # K = 0 is the same run for every measure and estimator
                    config = common(SIPOConfig(), args, normalize).training(
                        diversity_measure=measure,
                        diversity_features=FEATURES,
                        state_stack=STATE_STACK,
                        archives=archive_paths[:k],
                        delta=1.0,
                        archive_max_states=None,
                        rbf_estimator=estimator,
                        **({"rbf_coreset_size": size} if size else {}),
                    )
                    name = "SIPO K=0" if k == 0 else f"SIPO-{measure.upper()} K={k}"
                    if k and size:
                        name += f" coreset C={size}"
                    yield name + suffix, config


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ks", type=int, nargs="+", default=[0, 1, 3, 7], help="numbers of archives K")
    parser.add_argument("--measures", nargs="+", default=["rbf", "wd"], choices=["rbf", "wd"])
    parser.add_argument("--rounds", type=int, default=5, help="timed iterations per variant (after one warm-up)")
    parser.add_argument("--archive-states", type=int, default=16384)
    parser.add_argument("--batch", type=int, default=4000, help="train batch (env steps per iteration)")
    parser.add_argument("--minibatch", type=int, default=500)
    parser.add_argument("--epochs", type=int, default=10, help="PPO epochs (Table 10: 10)")
    parser.add_argument("--num-envs", type=int, default=8, help="vectorized envs in the env runner")
    parser.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=[256, 256],
        help="policy/value layers (RLlib's default [256, 256]; the tuned navigation examples use 64 64)",
    )
    parser.add_argument(
        "--rbf-estimators",
        nargs="+",
        default=["exact"],
        choices=["exact", "coreset"],
        help="SIPO-RBF estimators (rbf_estimator); coreset runs once per --coreset-sizes",
    )
    parser.add_argument("--coreset-sizes", type=int, nargs="+", default=[1024, 4096], help="rbf_coreset_size values")
    parser.add_argument(
        "--normalize-actions",
        nargs="+",
        default=[True],
        type=lambda text: {"true": True, "false": False}[text.lower()],
        help="RLlib's normalize_actions for every variant: true (RLlib's default), false, or both: true false",
    )
    parser.add_argument("--quick", action="store_true", help="K in {0, 3}, RBF only, 3 rounds")
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--csv", type=Path)
    args = parser.parse_args(argv)
    if args.quick:
        args.ks, args.measures, args.rounds = [0, 3], ["rbf"], 3

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    with tempfile.TemporaryDirectory() as tmp:
        paths = [
            write_uniform_archive(f"{tmp}/archive_{j}.parquet", args.archive_states, seed=j)
            for j in range(1, max(args.ks) + 1)
        ]
        algos = {name: config.build_algo() for name, config in variants(args, paths)}
        for algo in algos.values():
            algo.train()  # warm-up: JIT-free torch still pays first-call allocations
        times = {name: [] for name in algos}
        for _ in range(args.rounds):
            for name, algo in algos.items():
                start = time.perf_counter()
                algo.train()
                times[name].append(time.perf_counter() - start)
        for algo in algos.values():
            algo.stop()

    def ppo_of(name: str) -> float:
        """The median of the PPO run with the same normalize_actions setting."""
        return statistics.median(times["PPO" + (NO_NORMALIZE_SUFFIX if name.endswith(NO_NORMALIZE_SUFFIX) else "")])

    rows = [
        {
            "variant": name,
            "median_s_per_iter": round(statistics.median(t), 3),
            "min_s": round(min(t), 3),
            "max_s": round(max(t), 3),
            "ratio_to_PPO": round(statistics.median(t) / ppo_of(name), 3),
            "env_steps_per_s": round(args.batch / statistics.median(t)),
        }
        for name, t in times.items()
    ]
    table = pd.DataFrame(rows)
    header = (
        f"Navigation2D (4 landmarks), batch {args.batch}, minibatch {args.minibatch}, {args.epochs} epochs, "
        f"{args.num_envs} envs, layers {args.hidden}, archives of {args.archive_states} states x {STATE_STACK * len(FEATURES)} dims, "
        f"{args.rounds} alternating rounds (medians)"
    )
    markdown = header + "\n\n" + markdown_table(list(table.columns), table.astype(str).values.tolist())
    print(markdown)
    if args.markdown:
        args.markdown.write_text(markdown + "\n")
    if args.csv:
        table.to_csv(args.csv, index=False)
    return table


if __name__ == "__main__":
    main()
