"""Issue 15 research: what makes SIPO's policy 2 take another route where repeated PPO does not.

Policy 1 is taken from a finished repeated-PPO population of ``benchmarks/own_envs.py`` (its
iteration 1 is plain PPO, identical to SIPO's iteration 1), so each experiment trains only policy 2,
without Tune, from ``archive_1`` of that run, with ``delta`` / ``alpha`` set by the
:mod:`rllib_sipo.population.calibration` rules (``--set delta=auto`` / ``alpha=auto``) or by hand.
It prints one JSON line per experiment: the chosen values and their inputs, the route policy 2's
archive takes, the constraint diagnosis, and the per-iteration return, episode length, ``lambda_1``
and ``D_1``.

    python benchmarks/calib_research.py --baseline runs/own_envs/minigrid-empty8/ppo/default --seed 0 \\
        --set diversity_aggregate=mean --set delta=auto --set alpha=auto --set lambda_lr_rel=0.5
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from benchmarks.own_envs import (
    TASKS,
    parse_overrides,
    policy_strategies,
    policy_strategy,
    register_tasks,
    trial_history,
)

#: Research-only override: multiplier_lr = lambda_lr_rel / |delta| (a deficit of one delta moves lambda_j by lambda_lr_rel).
LAMBDA_LR_REL = "lambda_lr_rel"


def summarize(out: Path) -> str:
    """One markdown row per experiment and seed found under ``out`` (every seed, no selection)."""
    from rllib_sipo.population.progress import markdown_table

    rows = []
    for path in sorted(out.glob("*/*/seed*/result.json")):
        r = json.loads(path.read_text())
        lambdas = [h["lambda_1"] or 0.0 for h in r["history"]]
        first_active = next((i for i, v in enumerate(lambdas, 1) if v > 0), None)
        rows.append(
            [
                r["name"],
                r["seed"],
                r["policy_1"],
                r["policy_2"],
                " ".join(f"{k}:{v}" for k, v in sorted(r["counts_2"].items())),
                f"{r['delta']:.4g}",
                f"{r['alpha']:.4g}",
                f"{r['multiplier_lr']:.3g}",
                r["constraint"],
                f"{max(lambdas):.3g}",
                first_active or "-",
                f"{r['history'][-1]['D_1']:.4g}",
                f"{r['final_return']:.3f}",
                f"{r['history'][-1]['length']:.1f}",
            ]
        )
    headers = ["experiment", "seed", "policy 1", "policy 2", "policy 2 episodes", "delta", "alpha", "multiplier_lr"]
    headers += ["constraint", "max lambda_1", "first iter lambda_1 > 0", "last D_1", "last return", "last length"]
    return markdown_table(headers, rows)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), default="minigrid-empty8")
    parser.add_argument("--baseline", type=Path, help="method dir of a repeated-PPO own_envs run")
    parser.add_argument("--summarize", action="store_true", help="print the table of every experiment under --out")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=Path("runs/calib_research"))
    parser.add_argument("--name", default=None)
    args = parser.parse_args(argv)
    if args.summarize:
        print(summarize(args.out))
        return
    if args.baseline is None:
        parser.error("--baseline is required (the repeated-PPO run whose archive_1 is policy 1)")
    overrides = parse_overrides(args.overrides)

    import ray

    import rllib_sipo  # noqa: F401
    from rllib_sipo.algorithm import constants as C
    from rllib_sipo.algorithm.collect import collect_archive
    from rllib_sipo.diversity.calibration import AUTO
    from rllib_sipo.diversity.diagnostics import diagnose_constraint
    from rllib_sipo.population import manifest as M
    from rllib_sipo.population.calibration import auto_calibration, with_auto_defaults
    from rllib_sipo.population.experiment import build_sipo_config

    ray.init(
        address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False, configure_logging=False
    )
    register_tasks()
    task = TASKS[args.task]
    base_dir = args.baseline / f"seed{args.seed}"
    record = M.Manifest.load(str(base_dir)).policy(1)
    archive_1 = str(base_dir / record[M.ARCHIVE_PATH])
    history_1 = trial_history(str(base_dir / record[M.TRIAL_PATH]))

    config = dict(task.config, env=task.env_name, seed=1000 * args.seed + 1, diversity_measure="rbf")
    config.update({k: v for k, v in overrides.items() if k != LAMBDA_LR_REL})
    config = with_auto_defaults(config)  # what a population with delta: auto trains with (values set win)
    want_delta, want_alpha = config.get("delta") == AUTO, config.get("alpha") == AUTO
    probe = build_sipo_config({**config, "delta": 1.0, "alpha": 1.0})
    chosen = {}
    if want_delta or want_alpha:
        calibration = auto_calibration(probe, archive_1, policy_returns=[r["return"] for r in history_1])
        chosen = calibration.to_dict()
        print("calibration:", calibration.describe(), flush=True)
        if want_delta:
            config["delta"] = calibration.delta
        if want_alpha:
            config["alpha"] = calibration.alpha
    if LAMBDA_LR_REL in overrides:
        config["multiplier_lr"] = overrides[LAMBDA_LR_REL] / abs(config["delta"])
    config["archives"] = [archive_1]
    sipo_config = build_sipo_config(config)
    steps = args.steps or task.steps_per_policy
    name = args.name or ("-".join(f"{k}={v}" for k, v in sorted(overrides.items())) or "default")
    out = args.out / task.name / name / f"seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    algo = sipo_config.build_algo()
    rows = []
    try:
        while True:
            result = algo.train()
            sipo = result.get("sipo", {})
            rows.append(
                {
                    "steps": result.get("num_env_steps_sampled_lifetime"),
                    "return": result.get("env_runners", {}).get("episode_return_mean"),
                    "length": result.get("env_runners", {}).get("episode_len_mean"),
                    "lambda_1": sipo.get("lambda_1"),
                    "D_1": C.per_archive_value(sipo, C.DIVERSITY, 1),
                    "r_1": sipo.get("intrinsic_reward_mean_1"),
                }
            )
            if rows[-1]["steps"] >= steps:
                break
        archive_2 = str(out / "archive_2.parquet")
        collect_archive(algo, archive_2, num_episodes=20, explore=True, policy_index=2, overwrite=True)
    finally:
        algo.stop()
    counts_1 = policy_strategies(task, archive_1)
    counts_2 = policy_strategies(task, archive_2)
    diagnosis = diagnose_constraint(
        [r["lambda_1"] for r in rows],
        [np.nan if r["D_1"] is None else r["D_1"] for r in rows],
        delta=sipo_config.delta,
        lambda_max=sipo_config.multiplier_max,
    )
    summary = {
        "name": name,
        "seed": args.seed,
        "policy_1": policy_strategy(counts_1),
        "policy_2": policy_strategy(counts_2),
        "counts_2": dict(counts_2),
        "delta": sipo_config.delta,
        "alpha": sipo_config.alpha,
        "multiplier_lr": sipo_config.multiplier_lr,
        "constraint": diagnosis.state,
        "message": diagnosis.message,
        "final_return": rows[-1]["return"],
        "wall_s": round(time.time() - start, 1),
        "calibration": chosen,
        "history": rows,
    }
    (out / "result.json").write_text(json.dumps(summary, indent=1, default=float))
    short = {k: v for k, v in summary.items() if k not in ("history", "calibration")}
    print(json.dumps(short, default=float), flush=True)
    print("iter  steps  return  length  lambda_1  D_1   r_1")
    for i, r in enumerate(rows, 1):
        print(
            f"{i:4d} {r['steps']:6.0f} {r['return'] or 0:7.3f} {r['length'] or 0:7.1f} "
            f"{r['lambda_1'] or 0:8.3f} {r['D_1'] or 0:7.3f} {r['r_1'] or 0:6.3f}"
        )


if __name__ == "__main__":
    main()
