"""Env steps per second of the GRF adapter (``rllib_sipo.envs.football``, needs gfootball).

Two measurements, each in this one process (one core):

1. ``env``: the bare ``Football`` env of each scenario stepped with uniformly random actions for
   ``--seconds`` seconds (resets included), the cost floor of any training.
2. ``train``: SIPO training iterations of ``tuned_examples/football_3v1_wd.yaml`` (GRU model, shared
   policy) with no remote env runners, ``--batch`` env steps per iteration and the example's 15
   epochs, timed end to end (sampling + learning). The first iteration is a warm-up and is not timed.

    OMP_NUM_THREADS=1 python benchmarks/football_speed.py                    # both parts
    OMP_NUM_THREADS=1 python benchmarks/football_speed.py --part env --seconds 30
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from rllib_sipo.envs.football import SCENARIOS, Football
from rllib_sipo.population.progress import markdown_table

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def env_steps_per_second(scenario: str, seconds: float, seed: int = 0) -> dict:
    """Steps the bare env with random actions for ``seconds``; returns steps/s and episodes run."""
    env = Football(scenario=scenario)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps, episodes, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if not env.agents:
            env.reset()
            episodes += 1
        env.step({agent: int(rng.integers(19)) for agent in env.agents})
        steps += 1
    elapsed = time.perf_counter() - start
    env.close()
    return {"scenario": scenario, "agents": env.team_size, "env steps/s": round(steps / elapsed), "episodes": episodes}


def training_steps_per_second(batch: int, iterations: int) -> dict:
    """Times SIPO iterations of the 3v1 WD tuned example at ``batch`` env steps per iteration."""
    import ray

    from rllib_sipo.population.experiment import build_sipo_config, load_experiment_file

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    spec = load_experiment_file(os.path.join(REPO, "tuned_examples", "football_3v1_wd.yaml"))
    config = build_sipo_config(spec.config).env_runners(num_env_runners=0)
    config.training(train_batch_size_per_learner=batch, minibatch_size=batch // 2)
    algo = config.build_algo()
    try:
        algo.train()  # warm-up
        start = time.perf_counter()
        sampled = sum(algo.train()["env_runners"]["num_env_steps_sampled"] for _ in range(iterations))
        elapsed = time.perf_counter() - start
    finally:
        algo.stop()
        ray.shutdown()
    return {
        "setting": f"football_3v1_wd.yaml, batch {batch}, 15 epochs, local env runner",
        "env steps/s": round(sampled / elapsed),
        "s per iteration": round(elapsed / iterations, 1),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("env", "train", "both"), default="both")
    parser.add_argument("--seconds", type=float, default=20.0, help="per scenario (part env)")
    parser.add_argument("--batch", type=int, default=2000, help="env steps per iteration (part train)")
    parser.add_argument("--iterations", type=int, default=2, help="timed iterations (part train)")
    args = parser.parse_args(argv)
    if args.part in ("env", "both"):
        rows = [env_steps_per_second(s, args.seconds) for s in SCENARIOS]
        print(markdown_table(list(rows[0]), [list(r.values()) for r in rows]))
    if args.part in ("train", "both"):
        row = training_steps_per_second(args.batch, args.iterations)
        print(markdown_table(list(row), [list(row.values())]))


if __name__ == "__main__":
    main()
