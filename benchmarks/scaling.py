"""How far one machine scales: env runners per policy, and a sweep's populations at once.

Two measurements, printed as markdown tables (the README's "How far it scales"):

1. ``runners``: env steps/s of one population iteration (one RLlib training iteration of policy 2,
   i.e. SIPO-RBF against one archive) with 0, 1 and 2 env runners, on the tuned
   ``tuned_examples/navigation_4_rbf.yaml`` settings (batch 4000, 10 epochs, 32 envs in all: 32 in the
   trial's main process, 32 on one env runner, or 16 on each of two). The variants are built at once
   and trained alternately, one iteration each per round, medians of ``--rounds``, so machine load
   hits every variant alike.
2. ``sweep``: the wall time of the 4-sample sweep ``tuned_examples/navigation_sweep.yaml`` (2 x 2 grid
   over delta and alpha, 2 policies each) trained sequentially (``max_concurrent=1``) and with all
   four populations at once (``max_concurrent=4``), each into a fresh directory, beside each
   population's own wall time (from its manifest): a concurrent sweep takes about its longest
   population's time, and each population is slower when more of them share the cores.

Ray gets ``--num-cpus`` logical CPUs (default 6), more than this 2-core machine has, so that every
variant can be placed at once (2 env runners + the main process need 3; four sweep trials need 4):
processes then share the cores. Each row reports the 1-minute load average before and after it,
since other work on the machine changes the numbers.

    OMP_NUM_THREADS=1 python benchmarks/scaling.py                    # both parts
    OMP_NUM_THREADS=1 python benchmarks/scaling.py --part runners --rounds 5
    OMP_NUM_THREADS=1 python benchmarks/scaling.py --part sweep
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED

from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population.progress import markdown_table

REPO = Path(__file__).resolve().parents[1]
RUNNERS_FILE = REPO / "tuned_examples" / "navigation_4_rbf.yaml"
SWEEP_FILE = REPO / "tuned_examples" / "navigation_sweep.yaml"
TOTAL_ENVS = 32
RUNNER_COUNTS = (0, 1, 2)
ARCHIVE_EPISODES = 20


def load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


def runner_config(base: dict, runners: int, archive: str) -> dict:
    """The tuned navigation config with ``runners`` env runners sharing 32 envs, against ``archive``."""
    return dict(
        base,
        num_env_runners=runners,
        num_envs_per_env_runner=TOTAL_ENVS // max(runners, 1),
        archives=[archive],
        seed=1,
    )


def measure_runners(rounds: int, batch: int, epochs: int, directory: Path) -> tuple[list[str], list[list[str]]]:
    from rllib_sipo.algorithm.collect import collect_archive

    base = dict(X.load_experiment_file(str(RUNNERS_FILE)).config)
    base.update(train_batch_size_per_learner=batch, num_epochs=epochs, minibatch_size=min(500, batch))
    archive = str(directory / "archive_1.parquet")
    first = X.build_sipo_config(dict(base, num_env_runners=0)).build_algo()  # policy 1: plain PPO
    try:
        first.train()
        collect_archive(first, archive, num_episodes=ARCHIVE_EPISODES, policy_index=1)
    finally:
        first.stop()
    algos = {n: X.build_sipo_config(runner_config(base, n, archive)).build_algo() for n in RUNNER_COUNTS}
    times = {n: [] for n in algos}
    steps = {n: [] for n in algos}
    before = load()
    try:
        for algo in algos.values():
            algo.train()  # warm-up
        for _ in range(rounds):
            for n, algo in algos.items():
                start = time.perf_counter()
                result = algo.train()
                times[n].append(time.perf_counter() - start)
                steps[n].append(result[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED])
    finally:
        for algo in algos.values():
            algo.stop()
    after = load()
    baseline = statistics.median(times[0])
    headers = ["env runners", "envs each", "s / iter", "env steps/s", "speedup", "load"]
    rows = []
    for n in RUNNER_COUNTS:
        per_iter = statistics.median(times[n])
        rows.append(
            [
                str(n),
                str(TOTAL_ENVS // max(n, 1)),
                f"{per_iter:.3f}",
                f"{statistics.median(steps[n]) / per_iter:,.0f}",
                f"{baseline / per_iter:.2f}",
                f"{before} -> {after}",
            ]
        )
    return headers, rows


def measure_sweep(steps, directory: Path) -> tuple[list[str], list[list[str]]]:
    from rllib_sipo.population.sweep import train_sweep

    spec = X.load_experiment_file(str(SWEEP_FILE))
    stop = {"num_env_steps_sampled_lifetime": steps} if steps else spec.stop
    headers = [
        "sweep",
        "samples x policies",
        "max_concurrent",
        "wall s",
        "speedup",
        "populations' wall s (min-max)",
        "sum of populations' s",
        "load",
    ]
    rows, walls = [], {}
    for concurrent in (1, 4):
        before = load()
        start = time.perf_counter()
        result = train_sweep(
            spec.config,
            spec.settings.num_policies,
            str(directory / f"concurrent_{concurrent}"),
            stop,
            num_samples=spec.num_samples,
            max_concurrent=concurrent,
            archive_episodes=spec.settings.archive_episodes,
            progress_output=False,
        )
        walls[concurrent] = time.perf_counter() - start
        failed = [error for error in result.errors if error]
        assert not failed, failed
        # Each population's own wall time: the manifest's per-policy wall times (trial start to archive).
        own = [sum(float(r.get(M.WALL_TIME_S) or 0.0) for r in p.policies) for p in result.populations]
        rows.append(
            [
                f"navigation_sweep.yaml, stop {stop}",
                f"{len(result.samples)} x {spec.settings.num_policies}",
                str(concurrent),
                f"{walls[concurrent]:.0f}",
                f"{walls[1] / walls[concurrent]:.2f}",
                f"{min(own):.0f}-{max(own):.0f}",
                f"{sum(own):.0f}",
                f"{before} -> {load()}",
            ]
        )
    return headers, rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=["runners", "sweep", "both"], default="both")
    parser.add_argument("--rounds", type=int, default=5, help="timed iterations per env-runner variant")
    parser.add_argument("--batch", type=int, default=4000, help="train_batch_size_per_learner of the runner part")
    parser.add_argument("--epochs", type=int, default=10, help="num_epochs of the runner part")
    parser.add_argument("--steps", type=int, default=None, help="env steps per policy of the sweep (default: YAML's)")
    parser.add_argument("--num-cpus", type=int, default=6, help="logical CPUs of the local Ray instance")
    parser.add_argument("--markdown", type=Path, help="also write the tables to this file")
    args = parser.parse_args(argv)

    import ray

    ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
    threads = os.environ.get("OMP_NUM_THREADS", "unset")
    machine = f"{os.cpu_count()} cores, Ray num_cpus={args.num_cpus}, OMP_NUM_THREADS={threads}"
    sections = []
    with tempfile.TemporaryDirectory() as tmp:
        if args.part in ("runners", "both"):
            headers, rows = measure_runners(args.rounds, args.batch, args.epochs, Path(tmp))
            sections.append(
                f"One population iteration (SIPO-RBF, K = 1) of navigation_4_rbf.yaml, batch {args.batch}, "
                f"{args.epochs} epochs, {args.rounds} alternating rounds (medians); {machine}\n\n"
                + markdown_table(headers, rows)
            )
            print(sections[-1], flush=True)
        if args.part in ("sweep", "both"):
            headers, rows = measure_sweep(args.steps, Path(tmp))
            sections.append(
                f"A 4-sample sweep, sequential vs concurrent; {machine}\n\n" + markdown_table(headers, rows)
            )
            print(sections[-1], flush=True)
    if args.markdown:
        args.markdown.write_text("\n\n".join(sections) + "\n")
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
