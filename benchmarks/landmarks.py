"""Landmarks discovered by a population on the 2-D navigation env (paper Sec. 4.1, Table 1).

For N_L in {4, 5} landmarks, trains M = N_L policies per seed with the tuned SIPO-RBF and SIPO-WD
examples and, as the no-diversity reference, the same driver and settings with ``alpha = 0``
(repeated PPO). Each seed uses its own landmark layout (``env_config.layout_seed = seed``) and base
seed. A policy's landmark is the one its archive episodes (``archive_episodes`` stochastic
rollouts of the final policy, written by the driver) end on most often; the score of a seed is the
number of distinct landmarks over its population. Every seed is reported, not a selection. Every
method is the paper's Algorithm 1 (no restarts) but the ``-restart`` ones (:data:`RESTART_METHODS`).

    python benchmarks/landmarks.py                               # full: N_L 4 and 5, 6 seeds, 3 methods
    python benchmarks/landmarks.py --landmarks 4 --seeds 0 1 2 --methods rbf ppo
    python benchmarks/landmarks.py --steps 80000 --out runs/landmarks   # smaller budget per policy
    python benchmarks/landmarks.py --methods rbf wd --auto              # also delta/alpha "auto" rows
    python benchmarks/landmarks.py --methods rbf-step rbf-step-coreset  # exact vs coreset reward (issue 14)
    python benchmarks/landmarks.py --methods wd-restart                 # the SIPO-WD examples as shipped (restarts)

Runs are resumable (the driver's manifest): rerunning the same command skips finished populations.
Writes ``landmarks.csv`` and ``landmarks.md`` into ``--out``; ``--record NAME`` also keeps the rows and
their provenance for the manual's results page (:mod:`benchmarks.results_record`). Reference: the paper's iterative
learning finds 3.5 (0.5) of 4 and 4.5 (0.5) of 5 landmarks over 6 seeds.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import pandas as pd

import rllib_sipo  # noqa: F401
from rllib_sipo.envs import Navigation2D
from rllib_sipo.evaluation.archive_landmarks import archive_main_landmark
from rllib_sipo.population import manifest as M
from rllib_sipo.population.calibration import CALIBRATION
from rllib_sipo.population.driver import train_population
from rllib_sipo.population.experiment import DEFAULT_RESTART_PATIENCE, load_experiment_file
from rllib_sipo.population.progress import markdown_table

if __package__ in (None, ""):  # run as a script: make the repository's `benchmarks` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.results_record import (  # noqa: E402 (after the path fix)
    add_record_argument,
    finished_policies,
    record_run,
    refuse_unknown_record,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "tuned_examples"
#: Every-step scoring for the estimator parity rows (issue 14): the tuned SIPO-RBF example scores only
#: the final state, whose archives (~20 states) every estimator holds exactly. Here every state of an
#: episode is scored, D_j is the episode's mean novelty (so the tuned delta and alpha keep their scale),
#: and the archive keeps 2000 episodes' states in full (measured: 6k-24k states where the policy reaches a
#: landmark in 3-10 steps, up to 1.07M where its episodes run to the time limit), so 1024 coreset cells
#: hold several states each and the estimator really approximates.
EVERY_STEP = {"intrinsic_reward_at": "every_step", "diversity_aggregate": "mean", "archive_max_states": None}
#: Coreset size of the parity rows (README accuracy table: within 0.3% of the exact D_j on navigation archives).
PARITY_CORESET_SIZE = 1024
#: method -> (table label, tuned example's measure, settings replacing the example's).
METHODS = {
    "rbf": ("SIPO-RBF", "rbf", {}),
    "wd": ("SIPO-WD", "wd", {}),
    "ppo": ("PPO (alpha=0)", "rbf", {"alpha": 0.0}),
    # delta and alpha chosen by the driver after policy 1 (App. B.6 automated, issue 15); the rest as tuned.
    "rbf-auto": ("SIPO-RBF auto", "rbf", {"delta": "auto", "alpha": "auto"}),
    "wd-auto": ("SIPO-WD auto", "wd", {"delta": "auto", "alpha": "auto"}),
    # SIPO-WD with the exact optimal-transport potential instead of a critic (issue 15), the example's delta.
    "wd-exact": ("SIPO-WD exact", "wd", {"wd_estimator": "exact"}),
    "wd-exact-auto": ("SIPO-WD exact auto", "wd", {"wd_estimator": "exact", "delta": "auto", "alpha": "auto"}),
    # The same every-step SIPO-RBF population with the exact kernel and with the coreset estimator.
    "rbf-step": ("SIPO-RBF step exact", "rbf", EVERY_STEP),
    "rbf-step-coreset": (
        "SIPO-RBF step coreset",
        "rbf",
        {**EVERY_STEP, "rbf_estimator": "coreset", "rbf_coreset_size": PARITY_CORESET_SIZE},
    ),
}
#: Methods that restart a policy whose constraint is infeasible early (``sipo.restart_infeasible``, issue 15):
#: method -> (the method whose config it runs, population settings replacing the example's).
RESTART_METHODS = {
    "wd-restart": ("wd", {"restart_infeasible": 3}),
    "wd-auto-restart": ("wd-auto", {"restart_infeasible": 3}),
    # A longer patience: the first attempts of seed 0's and held-out seed 10's last policy (N_L = 4) were
    # slow starters, D_j below delta at multiplier_max for 5-6 iterations, then on an unvisited landmark.
    "wd-restart-p10": ("wd", {"restart_infeasible": 3, "restart_patience": 10}),
    "rbf-restart": ("rbf", {"restart_infeasible": 3}),
    "rbf-auto-restart": ("rbf-auto", {"restart_infeasible": 3}),
    # Restarts alone: repeated PPO (alpha = 0, no intrinsic reward) whose attempts are still abandoned when
    # D_j < delta at multiplier_max (the multipliers move, they weigh nothing): how much is rejection sampling.
    "ppo-restart": ("ppo", {"restart_infeasible": 3}),
}
#: Every other method runs the paper's Algorithm 1 (no restarts), whatever its example's ``sipo:`` block says,
#: so that its rows compare measures and settings, not restart rules. The SIPO-WD examples ship with
#: ``restart_infeasible: 3``: ``wd-restart`` (and ``wd-auto-restart``) run them as shipped.
ALGORITHM_1 = {"restart_infeasible": 0, "restart_patience": DEFAULT_RESTART_PATIENCE}
for _name, (_base, _settings) in RESTART_METHODS.items():
    METHODS[_name] = (f"{METHODS[_base][0]} restarts", METHODS[_base][1], METHODS[_base][2])
#: method -> archived episodes per policy, where it differs from the tuned example's.
ARCHIVE_EPISODES = {"rbf-step": 2000, "rbf-step-coreset": 2000}


def run_population(
    method: str,
    num_landmarks: int,
    seed: int,
    steps: int,
    out: Path,
    archive_episodes: Optional[int] = None,
    extra_config: Optional[Dict] = None,
) -> Dict:
    """One population of ``method`` on layout ``seed``; ``extra_config`` (e.g. ``num_gpus_per_learner``, for
    ``benchmarks/gpu_check.py``) goes on top of the example's config and the method's settings."""
    label, measure, overrides = METHODS[method]
    spec = load_experiment_file(str(EXAMPLES / f"navigation_{num_landmarks}_{measure}.yaml"))
    config = {**copy.deepcopy(spec.config), **overrides, **(extra_config or {})}
    config["env_config"] = {**config.get("env_config", {}), "layout_seed": seed}
    config["seed"] = 1000 * seed
    run_dir = out / f"nl{num_landmarks}" / method / f"seed{seed}"
    settings = {**ALGORITHM_1, **RESTART_METHODS.get(method, (None, {}))[1]}
    finished_before = finished_policies(run_dir)
    start = time.time()
    result = train_population(
        config,
        spec.settings.num_policies,
        str(run_dir),
        {"num_env_steps_sampled_lifetime": steps},
        archive_episodes=archive_episodes or ARCHIVE_EPISODES.get(method, spec.settings.archive_episodes),
        archive_explore=spec.settings.archive_explore,
        progress_output=False,
        **settings,
    )
    env = Navigation2D(num_landmarks=num_landmarks, layout_seed=seed)
    calibration = result.manifest.get(CALIBRATION) or {}
    policies, env_steps, archive_states, train_time, restarts = [], [], [], 0.0, []
    for record in result.manifest[M.POLICIES]:
        policies.append(archive_main_landmark(os.path.join(str(run_dir), record[M.ARCHIVE_PATH]), env))
        env_steps.append(M.policy_env_steps(record) or 0)
        restarts.append(len(record.get(M.RESTARTS) or []))
        archive_states.append(record.get(M.ARCHIVE_NUM_STATES) or 0)
        train_time += record.get(M.WALL_TIME_S) or 0.0
    distinct = len({p for p in policies if p >= 0})
    return {
        "N_L": num_landmarks,
        "method": label,
        "seed": seed,
        "distinct_landmarks": distinct,
        "policy_landmarks": " ".join(str(p) for p in policies),
        "restarts_per_policy": " ".join(str(r) for r in restarts),
        "env_steps_per_policy": int(np.mean(env_steps)),
        "archive_states_per_policy": int(np.mean(archive_states)),
        "delta": float(f"{calibration.get('delta', config['delta']):.4g}"),
        "alpha": float(f"{calibration.get('alpha', config['alpha']):.4g}"),
        "population_wall_s": round(train_time, 1),
        "this_call_s": round(time.time() - start, 1),
        "policies_trained_here": finished_policies(run_dir) - finished_before,
    }


def summarize(rows: List[Dict]) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    summary = (
        frame.groupby(["N_L", "method"], sort=False)
        .agg(
            seeds=("seed", "count"),
            mean=("distinct_landmarks", "mean"),
            std=("distinct_landmarks", lambda s: s.std(ddof=0)),
            per_seed=("distinct_landmarks", lambda s: " ".join(map(str, s))),
            env_steps_per_policy=("env_steps_per_policy", "mean"),
            wall_s_per_population=("population_wall_s", "mean"),
        )
        .reset_index()
    )
    summary["env_steps_per_policy"] = summary["env_steps_per_policy"].round().astype(int)
    summary["wall_s_per_population"] = summary["wall_s_per_population"].round(1)
    summary["distinct landmarks"] = [
        f"{m:.2f} ({s:.2f}) of {n}" for m, s, n in zip(summary["mean"], summary["std"], summary["N_L"])
    ]
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--landmarks", type=int, nargs="+", default=[4, 5], choices=[4, 5])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(6)), help="seeds (Table 1: 6)")
    parser.add_argument("--methods", nargs="+", default=["rbf", "wd", "ppo"], choices=sorted(METHODS))
    parser.add_argument(
        "--auto",
        action="store_true",
        help="also run each chosen SIPO method with delta and alpha on auto (rbf -> rbf-auto, wd -> wd-auto)",
    )
    parser.add_argument("--steps", type=int, default=None, help="env steps per policy (default: the YAML's stop)")
    parser.add_argument(
        "--archive-episodes",
        type=int,
        default=None,
        help="archived episodes per policy (default: the example's 20, or 2000 for the rbf-step rows)",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/landmarks"))
    add_record_argument(parser, "landmarks_nl4")
    args = parser.parse_args(argv)
    started = time.time()
    refuse_unknown_record(parser, args.record)
    if args.auto:
        args.methods += [
            f"{m}-auto" for m in args.methods if f"{m}-auto" in METHODS and f"{m}-auto" not in args.methods
        ]

    import ray

    # address="local": a Ray of our own, also where `ray start` left a cluster on the machine.
    ray.init(
        address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False, configure_logging=False
    )
    rows = []
    for num_landmarks in args.landmarks:
        for method in args.methods:
            spec = load_experiment_file(str(EXAMPLES / f"navigation_{num_landmarks}_{METHODS[method][1]}.yaml"))
            steps = args.steps or spec.stop["num_env_steps_sampled_lifetime"]
            for seed in args.seeds:
                row = run_population(method, num_landmarks, seed, steps, args.out, args.archive_episodes)
                rows.append(row)
                print(
                    f"N_L={num_landmarks} {row['method']:<14} seed {seed}: {row['distinct_landmarks']} distinct "
                    f"(policies -> landmarks {row['policy_landmarks']}), {row['population_wall_s']} s",
                    flush=True,
                )
    args.out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out / "landmarks_per_seed.csv", index=False)
    summarize(rows).to_csv(args.out / "landmarks.csv", index=False)
    text = render_tables(rows)
    (args.out / "landmarks.md").write_text(text)
    print(text)
    if args.record:
        print(f"recorded in {record_run(args.record, rows, 'benchmarks/landmarks.py', argv, started)}")


def render_tables(rows: List[Dict]) -> str:
    """The benchmark's Markdown: per N_L and method the distinct landmarks over seeds, then every seed."""
    summary = summarize(rows)
    columns = [
        "N_L",
        "method",
        "seeds",
        "distinct landmarks",
        "per_seed",
        "env_steps_per_policy",
        "wall_s_per_population",
    ]
    per_seed = pd.DataFrame(rows)
    table = markdown_table(columns, summary[columns].astype(str).values.tolist())
    seeds_table = markdown_table(list(per_seed.columns), per_seed.astype(str).values.tolist())
    return f"{table}\n\nPer seed:\n\n{seeds_table}\n"


if __name__ == "__main__":
    main()
